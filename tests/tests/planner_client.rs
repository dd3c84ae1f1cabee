//! A mission planner's generated client over real HTTP: `openapi-python-client` generates a
//! Python client from the document a real server serves, and `tests/python/planner_workflow.py`
//! drives a planner's whole workflow through it against that server and its simulated robots
//! (list the robots across pages, estimate a leg, read a report as JSON and CSV, change a
//! configuration with `If-Match` and see a stale one refused, follow a live stream).

use agent::bus::ZenohOptions;
use fleet_tests::fleet::{db_url, endpoint, eventually, fast, robot, seqs, server_with, within};
use fleet_tests::http::request;
use server::auth::{Role, Tokens};
use std::path::{Path, PathBuf};
use std::time::Duration;

const T: Duration = Duration::from_secs(60);

/// The generator and the Python that runs its client: `openapi-python-client` beside
/// `FLEET_PYTHON` (`.ci/run` installs both in its virtual environment), or `None` when they are
/// missing and `FLEET_REQUIRE_PYTHON` is not `1`.
fn generator() -> Option<(PathBuf, PathBuf)> {
    let python = PathBuf::from(std::env::var("FLEET_PYTHON").unwrap_or_else(|_| "python3".into()));
    let beside = python.parent().map(|d| d.join("openapi-python-client")).filter(|p| p.is_file());
    let imports = std::process::Command::new(&python)
        .args(["-c", "import httpx, attrs, dateutil"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    match beside {
        Some(generator) if imports => Some((python, generator)),
        _ => {
            assert!(
                std::env::var("FLEET_REQUIRE_PYTHON").as_deref() != Ok("1"),
                "FLEET_REQUIRE_PYTHON=1 but {} has no openapi-python-client beside it, or cannot import httpx, attrs \
                 and dateutil",
                python.display()
            );
            eprintln!("skipped: no openapi-python-client beside {}", python.display());
            None
        }
    }
}

/// Runs `cmd` under the test's timeout, failing with its whole output.
async fn run(what: &str, cmd: &mut tokio::process::Command) -> String {
    cmd.kill_on_drop(true);
    let out = within(T, what, cmd.output()).await.unwrap_or_else(|e| panic!("{what}: {e}"));
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{what} failed ({}):\n{stdout}\n{stderr}", out.status);
    stdout.into_owned()
}

/// The client generated from `doc`, as the package `fleet_energy_client` in `dir`.
async fn generate(generator: &Path, doc: &Path, dir: &Path) {
    let bin = generator.parent().expect("the generator's directory");
    // Its formatting hook (ruff) is installed beside it.
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let mut cmd = tokio::process::Command::new(generator);
    cmd.arg("generate").arg("--path").arg(doc).arg("--output-path").arg(dir.join("fleet_energy_client"));
    cmd.args(["--meta", "none", "--fail-on-warning"]).env("PATH", path);
    run("openapi-python-client generate", &mut cmd).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_planners_generated_python_client_runs_the_whole_workflow() {
    let Some((python, generator)) = generator() else { return };
    let dir = tempfile::tempdir().expect("dir");
    let ep = endpoint();
    let mut tokens = Tokens::in_memory();
    let planner = tokens.add("planner", Role::Operator).expect("token");
    let srv = server_with(&db_url(dir.path()), &[], std::slice::from_ref(&ep), tokens, false).await;
    let addr = srv.http_addr;
    let peer = || ZenohOptions { connect: vec![ep.clone()], ..ZenohOptions::default() };
    let start_ms = proto::clock::now_ms() - 60_000;
    let names = ["r-plan-a", "r-plan-b", "r-plan-c"];
    let mut robots = Vec::new();
    for name in names {
        robots.push(robot(fast(name), peer()).await);
    }
    // Each robot online and with the probes an estimate needs.
    for name in names {
        eventually(T, "the robot online with probes", || async {
            let probes = request(addr, "GET", &format!("/api/v1/robots/{name}/probes"), Some(&planner), None).await;
            let n = probes.json()["items"].as_array().map_or(0, Vec::len);
            if n >= 3 { Ok(()) } else { Err((name, probes.body)) }
        })
        .await;
    }
    // One robot stops, so its report is the same however often it is read once its last sample
    // (sequence number `sent - 1`; the writer commits in order) is stored.
    let stopped = robots.pop().expect("robot");
    let stopped_name = stopped.name.clone();
    let sent = stopped.stop().await.telemetry_sent as i64;
    eventually(T, "the stopped robot's last sample stored", || async {
        let newest = seqs(&srv.db, &stopped_name).await.into_iter().map(|(_, seq)| seq).max();
        if newest == Some(sent - 1) { Ok(()) } else { Err((newest, sent)) }
    })
    .await;
    let end_ms = proto::clock::now_ms() + 60_000;

    let doc = request(addr, "GET", "/api/v1/openapi.json", None, None).await;
    assert_eq!(doc.status, 200, "{}", doc.body);
    let doc_path = dir.path().join("openapi.json");
    std::fs::write(&doc_path, &doc.body).expect("write the document");
    generate(&generator, &doc_path, dir.path()).await;

    let script = fleet_tests::repo_root().join("tests/python/planner_workflow.py");
    let mut cmd = tokio::process::Command::new(&python);
    cmd.arg(&script).arg(format!("http://{addr}")).arg(&planner);
    cmd.arg(start_ms.to_string()).arg(end_ms.to_string()).env("PYTHONPATH", dir.path());
    let stdout = run("the planner's workflow", &mut cmd).await;
    let seen: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    eprintln!("the generated client saw: {seen:#}");

    // Every robot, two a page.
    assert_eq!(seen["robots"], serde_json::json!(names), "{seen}");
    assert_eq!(seen["pages"], 2, "{seen}");
    // The leg's estimate is its J/m times the distance; the fleet's ranking is cheapest first.
    let est = &seen["estimate"];
    let (jpm, energy) = (est["j_per_m"].as_f64().expect("j/m"), est["energy_j"].as_f64().expect("energy"));
    assert!(jpm > 0.0 && (energy - 100.0 * jpm).abs() < 1e-6 * energy, "{est}");
    let ranked: Vec<f64> =
        seen["ranked_j_per_m"].as_array().expect("ranked").iter().filter_map(|v| v.as_f64()).collect();
    assert!(!ranked.is_empty() && ranked.windows(2).all(|w| w[0] <= w[1]), "{seen}");
    // The stopped robot's report through the client is the server's, in JSON and in CSV.
    let direct = request(
        addr,
        "GET",
        &format!("/api/v1/reports/energy?from={start_ms}&to={end_ms}&group_by=robot"),
        Some(&planner),
        None,
    )
    .await
    .json();
    let direct_energy = direct["groups"]
        .as_array()
        .expect("groups")
        .iter()
        .find(|g| g["key"] == stopped_name.as_str())
        .and_then(|g| g["energy_j"].as_f64())
        .unwrap_or_else(|| panic!("{stopped_name} in {direct}"));
    let client_energy = seen["report"]["groups"][&stopped_name].as_f64().expect("the client's group");
    assert!(direct_energy > 0.0 && client_energy == direct_energy, "{client_energy} vs {direct_energy}");
    let csv_energy = seen["csv"][&stopped_name].as_f64().expect("the CSV's group");
    assert!((csv_energy - direct_energy).abs() <= 1e-6, "{csv_energy} vs {direct_energy}");
    assert_eq!(format!("{}\n", seen["csv_header"].as_str().expect("header")), server::http::reports::CSV_HEADER);
    // A change with the version read lands; the same version again is stale.
    let config = &seen["config"];
    assert!([200, 202].contains(&config["change_status"].as_i64().expect("status")), "{config}");
    assert_ne!(config["etag"], config["new_etag"], "{config}");
    assert_eq!(config["stale_status"], 412, "{config}");
    // The live stream's events parsed with the generated models.
    let stream = &seen["stream"];
    for (event, at_least) in [("telemetry", 1), ("state", 1), ("heartbeat", 2)] {
        assert!(stream[event].as_i64() >= Some(at_least), "{event} in {stream}");
    }

    for r in robots {
        r.stop().await;
    }
    srv.stop().await;
}
