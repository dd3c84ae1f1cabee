//! `fleet-demo`: the server plus simulated robots on loopback Zenoh with mutual TLS (a throwaway
//! fleet PKI under the demo's directory), in one command. The server is the production one;
//! the robots are the agent's simulated robot (`agent::simrobot`), each in its own session.

use agent::control::ControllerKind;
use agent::simrobot::{self, SimSetup};
use server::pki::{PkiDir, PkiError};
use server::serve::{self, ServeError, ServeOptions};
use session::ZenohOptions;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::sync::watch;

/// The robot id the demo enrols for the user to join with.
pub const SPARE_ROBOT: &str = "my-robot";

/// The demo's fleet over mutual TLS: the server's Zenoh options, each robot's, and the file a
/// robot of the user's joins with.
#[derive(Debug, Clone)]
pub struct SecureFleet {
    pub server: ZenohOptions,
    pub robots: Vec<(SimSetup, ZenohOptions)>,
    /// `SPARE_ROBOT`'s enrolled Zenoh file, and a state directory for it.
    pub spare: PathBuf,
    pub state: PathBuf,
}

/// Makes (or reuses) the fleet PKI in `dir/pki` with the server listening on `listen`, and
/// enrols each robot and [`SPARE_ROBOT`] into `dir/robots/<id>.json5`; each robot keeps its
/// configuration in `dir/state/<id>/`.
pub fn secure_fleet(dir: &Path, listen: &str, robots: Vec<SimSetup>) -> Result<SecureFleet, PkiError> {
    let pki = PkiDir::new(dir.join("pki"));
    if !pki.ca_cert().exists() {
        pki.init(&["localhost".into(), "127.0.0.1".into()], listen)?;
    }
    let file = |id: &str| dir.join("robots").join(format!("{id}.json5"));
    let mut joined = Vec::new();
    for mut setup in robots {
        // Each robot keeps what it was told across demo restarts, as a real robot does.
        setup.state_dir = Some(dir.join("state").join(&setup.robot));
        let out = file(&setup.robot);
        pki.enroll(&setup.robot, listen, &out)?;
        joined.push((setup, ZenohOptions { config_file: Some(out), ..ZenohOptions::default() }));
    }
    let spare = file(SPARE_ROBOT);
    pki.enroll(SPARE_ROBOT, listen, &spare)?;
    Ok(SecureFleet {
        server: ZenohOptions { config_file: Some(pki.server_config()), ..ZenohOptions::default() },
        robots: joined,
        spare,
        state: dir.join("state").join(SPARE_ROBOT),
    })
}

/// The demo's robots: environments and apps in turn, so the fleet shows different optima.
pub fn robots(n: usize) -> Vec<SimSetup> {
    let envs = ["low", "medium", "high", "mixed"];
    let apps = ["reconstruction", "corners", "filtered-corners"];
    (0..n)
        .map(|i| SimSetup {
            environment: envs[i % envs.len()].into(),
            app: apps[i % apps.len()].into(),
            controller: ControllerKind::Frontier,
            seed: i as u64 + 1,
            noise: Some(0.02),
            ..SimSetup::new(&format!("robot-{}", i + 1))
        })
        .collect()
}

/// Runs the server (with `fleet`'s Zenoh options) and the robots until SIGINT/SIGTERM.
pub async fn run(opts: ServeOptions, fleet: SecureFleet) -> Result<(), ServeError> {
    let opts = ServeOptions { zenoh: fleet.server.clone(), ..opts };
    let running = serve::start(&opts).await?;
    let url = format!("http://{}/", running.http_addr);
    println!("fleet-energy demo: {} simulated robots over mutual TLS", fleet.robots.len());
    println!("dashboard: {url}");
    println!(
        "join another robot: fleet-agent run --robot-id {SPARE_ROBOT} --state-dir {} --zenoh-config {}",
        fleet.state.display(),
        fleet.spare.display()
    );
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = Vec::new();
    for (setup, zenoh) in fleet.robots {
        let mut stop = stop_rx.clone();
        tasks.push(tokio::spawn(async move {
            let name = setup.robot.clone();
            let session = match zenoh.open().await {
                Ok(s) => s,
                Err(e) => return tracing::error!(robot = %name, error = %e, "robot could not join"),
            };
            let shutdown = async move {
                let _ = stop.wait_for(|s| *s).await;
            };
            if let Err(e) = simrobot::run(&session, setup, shutdown).await {
                tracing::error!(robot = %name, error = %e, "robot stopped");
            }
            let _ = session.close().await;
        }));
    }
    serve::signal().await;
    let _ = stop_tx.send(true);
    for t in tasks {
        let _ = tokio::time::timeout(Duration::from_secs(5), t).await;
    }
    running.stop().await;
    Ok(())
}
