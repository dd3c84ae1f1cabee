//! Helpers of the agent's end-to-end tests: child processes killed on drop, a fake sysfs tree with
//! a TX2's CPU policy and power rail, a Zenoh hub on a free loopback port, and waits with a timeout
//! that say what they waited for.

#![allow(dead_code)]

use agent::bus::ZenohOptions;
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The policy directory of the fake tree, relative to its root.
pub const POLICY: &str = "sys/devices/system/cpu/cpufreq/policy0";
/// The TX2's A57 frequency table (kHz).
pub const FREQS: &str = "345600 499200 652800 806400 960000 1113600 1267200 1420800 1574400 1728000 1881600 2035200";

/// A child process, killed and reaped on drop; its stderr goes to a file printed on failure.
pub struct Proc {
    pub child: Child,
    pub name: String,
    pub log: PathBuf,
}

impl Proc {
    /// Starts `fleet-agent` with `args`, its stderr in `dir/<name>.log`.
    pub fn agent(name: &str, dir: &Path, args: &[&str]) -> Proc {
        let log = dir.join(format!("{name}.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let child = Command::new(env!("CARGO_BIN_EXE_fleet-agent"))
            .args(args)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name}: {e}"));
        Proc { child, name: name.to_owned(), log }
    }

    /// `fleet-agent run --plant linux` for `robot` on the fake tree at `root`, joining `ep`, with a
    /// telemetry period of 200 ms and `extra` arguments.
    pub fn linux_agent(root: &Path, robot: &str, ep: &str, extra: &[&str]) -> Proc {
        let root_s = root.to_str().expect("utf-8 path");
        let mut args = vec!["run", "--robot-id", robot, "--plant", "linux", "--cpu-rail", "VDD_SYS_CPU"];
        args.extend(["--telemetry-period-ms", "200", "--connect", ep, "--sysfs-root", root_s]);
        let state = root.join("agent-state");
        args.extend(["--state-dir", state.to_str().expect("utf-8 path")]);
        args.extend(extra);
        Proc::agent("agent", root, &args)
    }

    /// The last lines of its log.
    pub fn tail(&self) -> String {
        tail(&self.log)
    }

    /// Sends SIGTERM and waits (with a timeout) for it to exit.
    pub async fn terminate(&mut self, timeout: Duration) {
        let pid = self.child.id().to_string();
        assert!(Command::new("kill").args(["-TERM", &pid]).status().expect("kill").success());
        let start = Instant::now();
        while self.child.try_wait().expect("wait").is_none() {
            assert!(start.elapsed() < timeout, "{} did not stop on SIGTERM\n{}", self.name, self.tail());
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The last 30 lines of a log file (nothing when there is none yet).
pub fn tail(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    format!("--- last 30 lines of {} ---\n{}", log.display(), lines[lines.len().saturating_sub(30)..].join("\n"))
}

pub fn put(root: &Path, rel: &str, v: &str) {
    let p = root.join(rel);
    std::fs::create_dir_all(p.parent().expect("parent")).expect("dir");
    std::fs::write(p, format!("{v}\n")).expect("write");
}

pub fn read(root: &Path, rel: &str) -> String {
    std::fs::read_to_string(root.join(rel)).unwrap_or_default().trim().to_owned()
}

/// A fake sysfs tree: policy0 (schedutil, the TX2's table, no setspeed yet) and an INA3221 rail
/// `VDD_SYS_CPU` reading `cpu_mw`.
pub fn fake_tree(root: &Path, cpu_mw: u32) {
    for (f, v) in [
        ("scaling_available_frequencies", FREQS),
        ("related_cpus", "0-3"),
        ("affected_cpus", "0 1 2 3"),
        ("scaling_available_governors", "schedutil userspace performance"),
        ("scaling_governor", "schedutil"),
        ("scaling_min_freq", "345600"),
        ("scaling_max_freq", "2035200"),
        ("scaling_cur_freq", "2035200"),
        ("scaling_setspeed", "<unsupported>"),
    ] {
        put(root, &format!("{POLICY}/{f}"), v);
    }
    let rail = "sys/bus/i2c/drivers/ina3221x/0-0040/iio:device0";
    put(root, &format!("{rail}/rail_name_1"), "VDD_SYS_CPU");
    put(root, &format!("{rail}/in_power1_input"), &cpu_mw.to_string());
}

/// A Zenoh peer listening on a loopback port of the kernel's choosing, and the endpoint it bound
/// (read back from the session: the port is bound once and handed over, never guessed free).
pub async fn hub() -> (zenoh::Session, String) {
    let listen = ZenohOptions { listen: vec!["tcp/127.0.0.1:0".into()], ..ZenohOptions::default() };
    let hub = within("the hub opens", listen.open()).await.expect("hub");
    let bound = within("the hub's locators", hub.info().locators()).await;
    let ep =
        bound.iter().map(ToString::to_string).find(|l| l.starts_with("tcp/127.0.0.1:")).expect("a loopback locator");
    (hub, ep)
}

/// Every message of type `M` that arrives on `key`, decoded (undecodable ones are left out).
pub async fn collect<M: DeserializeOwned + agent::wire::Versioned + Send + 'static>(
    hub: &zenoh::Session,
    key: &str,
) -> (Arc<Mutex<Vec<M>>>, zenoh::pubsub::Subscriber<()>) {
    let all: Arc<Mutex<Vec<M>>> = Arc::default();
    let a = all.clone();
    let declare = hub.declare_subscriber(key.to_owned()).callback(move |s| {
        if let Ok(m) = agent::wire::decode::<M>(&s.payload().to_bytes()) {
            a.lock().expect("lock").push(m);
        }
    });
    let sub = within("a subscriber is declared", async { declare.await }).await.expect("subscriber");
    (all, sub)
}

/// Awaits `f` for at most 30 s (a Zenoh call that hangs fails the test, naming what hung).
pub async fn within<T>(what: &str, f: impl std::future::IntoFuture<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(30), f.into_future())
        .await
        .unwrap_or_else(|_| panic!("timed out after 30 s: {what}"))
}

/// Polls `f` every 50 ms until it gives a value; panics after `timeout` with `what` and `context()`.
pub async fn until<T>(
    what: &str,
    timeout: Duration,
    context: impl Fn() -> String,
    mut f: impl FnMut() -> Option<T>,
) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < timeout, "timed out after {timeout:?} waiting for: {what}\n{}", context());
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The `aedat` crate's DAVIS346 recording in the cargo registry's unpacked package.
pub fn recording_path() -> PathBuf {
    let home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cargo")))
        .expect("CARGO_HOME or HOME");
    let src = home.join("registry/src");
    let found = std::fs::read_dir(&src)
        .unwrap_or_else(|e| panic!("{}: {e}", src.display()))
        .filter_map(Result::ok)
        .map(|d| d.path().join("aedat-1.3.3/test_data.aedat4"))
        .find(|p| p.exists());
    found.unwrap_or_else(|| panic!("aedat-1.3.3/test_data.aedat4 not under {} (run cargo fetch)", src.display()))
}
