//! What a robot keeps across reboots: the configuration it last applied, so that a robot that
//! restarts while the server is away comes back as its operator left it.
//!
//! One file, `config.json` in the state directory (`fleet-agent run --state-dir`, systemd's
//! `StateDirectory=`), written whole: a temporary file beside it, fsync, rename over the old one,
//! fsync of the directory. A reader sees the old file or the new one, never half of one. On
//! start the file is read back and checked like any proposal: its schema, the robot it belongs
//! to, and every value against the robot's grid; a file that fails is refused whole, with the
//! reason, and the robot starts on its safe defaults.

use proto::grid::Grid;
use proto::params::ControlParams;
use proto::wire::{ConfigWire, SCHEMA_VERSION};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The file's name in the state directory.
pub const CONFIG_FILE: &str = "config.json";

/// Largest file read back: a configuration is a few hundred bytes.
const MAX_FILE_BYTES: u64 = 64 * 1024;

/// A robot's state directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateDir {
    dir: PathBuf,
}

/// The file as written.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Stored {
    schema: u32,
    robot: String,
    config: ConfigWire,
}

/// Why a stored configuration was not used.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("state directory {dir}: {source}")]
    Dir { dir: PathBuf, source: std::io::Error },
    #[error("{file}: {source}")]
    Read { file: PathBuf, source: std::io::Error },
    #[error("{file} is {bytes} bytes, more than a configuration ({MAX_FILE_BYTES} at most)")]
    TooLarge { file: PathBuf, bytes: u64 },
    #[error("{file} is not a stored configuration: {reason}")]
    Malformed { file: PathBuf, reason: String },
    #[error("{file} has schema {found}, this agent reads {SCHEMA_VERSION}")]
    Schema { file: PathBuf, found: u32 },
    #[error("{file} belongs to robot {found:?}, not {expected:?}")]
    OtherRobot { file: PathBuf, found: String, expected: String },
    #[error("{file} does not fit this robot's grid: {reason}")]
    OffGrid { file: PathBuf, reason: String },
    #[error("writing {file}: {source}")]
    Write { file: PathBuf, source: std::io::Error },
}

impl StateDir {
    /// The state directory `dir`, created if missing and checked writable (so that a robot
    /// that could not keep its configuration says so at start, not at the first change).
    pub fn open(dir: impl Into<PathBuf>) -> Result<StateDir, StateError> {
        let dir = dir.into();
        let fail = |source| StateError::Dir { dir: dir.clone(), source };
        std::fs::create_dir_all(&dir).map_err(fail)?;
        let probe = dir.join(".write-check");
        std::fs::write(&probe, b"").map_err(fail)?;
        std::fs::remove_file(&probe).map_err(fail)?;
        Ok(StateDir { dir })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    fn file(&self) -> PathBuf {
        self.dir.join(CONFIG_FILE)
    }

    /// The configuration `robot` last applied, checked against `grid`; `Ok(None)` when none was
    /// ever stored.
    pub fn load(&self, robot: &str, grid: &Grid) -> Result<Option<ControlParams>, StateError> {
        let file = self.file();
        let meta = match std::fs::metadata(&file) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(StateError::Read { file, source }),
            Ok(m) => m,
        };
        if meta.len() > MAX_FILE_BYTES {
            return Err(StateError::TooLarge { file, bytes: meta.len() });
        }
        let bytes = std::fs::read(&file).map_err(|source| StateError::Read { file: file.clone(), source })?;
        let stored: Stored = serde_json::from_slice(&bytes)
            .map_err(|e| StateError::Malformed { file: file.clone(), reason: e.to_string() })?;
        if stored.schema != SCHEMA_VERSION {
            return Err(StateError::Schema { file, found: stored.schema });
        }
        if stored.robot != robot {
            return Err(StateError::OtherRobot { file, found: stored.robot, expected: robot.to_owned() });
        }
        let params = stored
            .config
            .to_params(grid)
            .map_err(|e| StateError::OffGrid { file: file.clone(), reason: e.to_string() })?;
        Ok(Some(params))
    }

    /// Stores `config` as what `robot` runs now, whole or not at all.
    pub fn save(&self, robot: &str, config: &ConfigWire) -> Result<(), StateError> {
        let file = self.file();
        let fail = |source| StateError::Write { file: file.clone(), source };
        let stored = Stored { schema: SCHEMA_VERSION, robot: robot.to_owned(), config: config.clone() };
        let bytes = serde_json::to_vec_pretty(&stored).map_err(|e| fail(std::io::Error::other(e)))?;
        let tmp = self.dir.join(format!(".{CONFIG_FILE}.tmp"));
        let mut out = std::fs::File::create(&tmp).map_err(fail)?;
        out.write_all(&bytes).map_err(fail)?;
        out.sync_all().map_err(fail)?;
        drop(out);
        std::fs::rename(&tmp, &file).map_err(fail)?;
        // The rename is durable only once the directory is.
        std::fs::File::open(&self.dir).and_then(|d| d.sync_all()).map_err(fail)?;
        Ok(())
    }
}

/// The parameters a robot starts on: what `state` holds for `robot` when it is usable on `grid`
/// and `buildable` accepts it, else `defaults`; a refusal is logged once, with its reason.
pub fn starting_params(
    state: Option<&StateDir>,
    robot: &str,
    grid: &Grid,
    defaults: ControlParams,
    buildable: impl Fn(&ControlParams) -> Result<(), String>,
) -> ControlParams {
    let Some(state) = state else { return defaults };
    match state.load(robot, grid) {
        Ok(None) => defaults,
        Ok(Some(stored)) => match buildable(&stored) {
            Ok(()) => {
                tracing::info!(dir = %state.path().display(), "starting on the configuration this robot last applied");
                stored
            }
            Err(reason) => {
                tracing::warn!(%reason, "the stored configuration cannot run here; starting on the safe defaults");
                defaults
            }
        },
        Err(e) => {
            tracing::warn!(error = %e, "stored configuration refused; starting on the safe defaults");
            defaults
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::params::{ControllerKind, ParamsInput};
    use proto::units::{Khz, MetresPerSecond};

    fn grid() -> Grid {
        Grid { freqs: vec![Khz(1_000_000), Khz(2_000_000)], speeds: vec![MetresPerSecond(0.5), MetresPerSecond(1.0)] }
    }

    fn changed() -> ControlParams {
        let input: ParamsInput =
            serde_json::from_str(r#"{"settle_ms": 777, "pinned": {"freq_khz": 1000000, "speed_mps": 0.5}}"#)
                .expect("input");
        ControlParams::defaults(&grid(), ControllerKind::Frontier).with(&input, &grid()).expect("valid")
    }

    #[test]
    fn a_saved_configuration_is_loaded_back_and_nothing_is_left_beside_it() {
        let dir = tempfile::tempdir().expect("dir");
        let state = StateDir::open(dir.path().join("state")).expect("open");
        assert_eq!(state.load("r1", &grid()).expect("load"), None, "nothing stored yet");
        state.save("r1", &ConfigWire::from_params(&changed(), &grid())).expect("save");
        assert_eq!(state.load("r1", &grid()).expect("load"), Some(changed()));
        let names: Vec<String> = std::fs::read_dir(state.path())
            .expect("list")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, [CONFIG_FILE], "no temporary file left");
    }

    #[test]
    fn a_bad_file_is_refused_whole_naming_why() {
        let dir = tempfile::tempdir().expect("dir");
        let state = StateDir::open(dir.path()).expect("open");
        state.save("r1", &ConfigWire::from_params(&changed(), &grid())).expect("save");
        let good = std::fs::read_to_string(dir.path().join(CONFIG_FILE)).expect("read");
        let off_grid = good.replace("1000000", "1234567");
        assert_ne!(off_grid, good);
        // (file contents, robot asking, grid, text the refusal must hold)
        let table: Vec<(String, &str, Grid, &str)> = vec![
            (good[..good.len() / 2].to_owned(), "r1", grid(), "not a stored configuration"),
            ("not json at all".into(), "r1", grid(), "not a stored configuration"),
            (String::new(), "r1", grid(), "not a stored configuration"),
            (good.clone(), "r2", grid(), "belongs to robot \"r1\", not \"r2\""),
            (off_grid, "r1", grid(), "does not fit this robot's grid"),
            (good.replace("\"schema\": 2", "\"schema\": 9"), "r1", grid(), "has schema 9"),
            (good.replacen('{', "{\"extra\": 1, ", 1), "r1", grid(), "unknown field `extra`"),
            ("x".repeat(70_000), "r1", grid(), "more than a configuration"),
        ];
        for (contents, robot, grid, text) in table {
            std::fs::write(dir.path().join(CONFIG_FILE), &contents).expect("write");
            let err = state.load(robot, &grid).expect_err(text);
            assert!(err.to_string().contains(text), "{text:?} not in {err}");
        }
    }

    #[test]
    fn a_directory_that_cannot_be_written_is_refused_at_open() {
        let dir = tempfile::tempdir().expect("dir");
        let file = dir.path().join("a-file");
        std::fs::write(&file, b"").expect("write");
        let err = StateDir::open(file.join("state")).expect_err("a directory under a file");
        assert!(err.to_string().starts_with("state directory "), "{err}");
    }
}
