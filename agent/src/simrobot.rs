//! A ready-made simulated robot online: what `fleet-agent run --plant sim`, the server's demo and the
//! end-to-end tests start.

use crate::bus::BusError;
use crate::control::{self, ControlParams, ControllerKind};
use crate::plant::sim::{self, Oracle, Profile, ProfileError, SimRobot};
use crate::runtime::Agent;
use crate::service::{self, ControllerFactory, RobotSpec, Summary};
use std::future::Future;
use std::time::Duration;
use zenoh::Session;

/// Everything that defines a simulated robot.
#[derive(Debug, Clone)]
pub struct SimSetup {
    pub robot: String,
    pub profile: String,
    pub environment: String,
    pub app: String,
    pub controller: ControllerKind,
    pub seed: u64,
    pub noise: Option<f64>,
    pub period: Duration,
    pub speedup: f64,
    /// Where it keeps its configuration across restarts (none: it starts on its defaults).
    pub state_dir: Option<std::path::PathBuf>,
}

impl SimSetup {
    /// A robot with the defaults of `fleet-agent run`.
    pub fn new(robot: &str) -> Self {
        Self {
            robot: robot.to_owned(),
            profile: "tx2".into(),
            environment: "mixed".into(),
            app: "reconstruction".into(),
            controller: ControllerKind::Frontier,
            seed: 1,
            noise: None,
            period: Duration::from_secs(1),
            speedup: 1.0,
            state_dir: None,
        }
    }
}

/// A simulated robot that could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Profile(#[from] ProfileError),
    #[error("environment file {0} defines no environment")]
    EmptyEnvironment(String),
    #[error("controller {0} cannot be built")]
    Controller(ControllerKind),
    #[error(transparent)]
    Plant(#[from] crate::plant::PlantError),
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    State(#[from] crate::state::StateError),
}

/// Runs `setup` online on `session` until `shutdown` resolves.
pub async fn run(session: &Session, setup: SimSetup, shutdown: impl Future<Output = ()>) -> Result<Summary, SimError> {
    let profile = Profile::load(&setup.profile)?;
    let env = sim::load_environments(&setup.environment)?
        .into_iter()
        .next()
        .ok_or_else(|| SimError::EmptyEnvironment(setup.environment.clone()))?;
    let app = profile.app(&setup.app)?.clone();
    let state = setup.state_dir.clone().map(crate::state::StateDir::open).transpose()?;
    let factory: ControllerFactory = {
        let (profile, app, env) = (profile.clone(), app.clone(), env.clone());
        Box::new(move |p: &ControlParams| match (p.controller, p.pinned) {
            (ControllerKind::Oracle, None) => {
                Ok(Box::new(Oracle::new(&profile, &app, &env, p.throughput_min, true)) as Box<dyn control::Controller>)
            }
            _ => control::build(p, &profile.grid).ok_or_else(|| format!("controller {} cannot be built", p.controller)),
        })
    };
    let defaults = ControlParams::defaults(&profile.grid, setup.controller);
    let params =
        crate::state::starting_params(state.as_ref(), &setup.robot, &profile.grid, defaults, |p| factory(p).map(drop));
    let controller = factory(&params).map_err(|_| SimError::Controller(params.controller))?;
    let tick = Duration::from_secs_f64(profile.tick_s);
    let mut robot = SimRobot::new(profile.clone(), app, env, setup.seed, true);
    if let Some(n) = setup.noise {
        robot = robot.with_noise(n);
    }
    let agent = Agent::new(robot, controller, tick)?;
    let spec = RobotSpec {
        robot: setup.robot.clone(),
        boot: RobotSpec::new_boot(),
        period: setup.period,
        speedup: setup.speedup,
        plant: "sim".into(),
        profile: profile.name.clone(),
        app: setup.app.clone(),
        state,
    };
    Ok(service::run(session, agent, params, factory, spec, shutdown).await?)
}
