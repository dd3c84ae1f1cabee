//! `fleet-server demo`: the server plus simulated robots on loopback Zenoh, in one command.

use crate::serve::{self, ServeError, ServeOptions};
use agent::bus::ZenohOptions;
use agent::control::ControllerKind;
use agent::simrobot::{self, SimSetup};
use std::time::Duration;
use tokio::sync::watch;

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

/// Runs the server and `robots` until SIGINT/SIGTERM.
pub async fn run(opts: ServeOptions, robots: Vec<SimSetup>) -> Result<(), ServeError> {
    let running = serve::start(&opts).await?;
    let url = format!("http://{}/", running.http_addr);
    println!("fleet-energy demo: {} simulated robots", robots.len());
    println!("dashboard: {url}");
    println!("join another robot: fleet-agent run --robot-id my-robot --connect {}", opts.zenoh.listen.join(","));
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut tasks = Vec::new();
    for setup in robots {
        let zenoh = ZenohOptions { connect: opts.zenoh.listen.clone(), ..ZenohOptions::default() };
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
