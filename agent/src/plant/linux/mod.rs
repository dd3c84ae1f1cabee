//! Linux hardware backends on sysfs: the CPU frequency knob (cpufreq) and power meters (Jetson
//! INA3221 over IIO or hwmon, Intel RAPL, generic hwmon). The sysfs root is a constructor argument,
//! so tests run on fake trees in temporary directories.

pub mod cpufreq;
pub mod plant;
pub mod power;

use std::path::{Path, PathBuf};

/// A sysfs access that failed, naming the path.
#[derive(Debug, thiserror::Error)]
pub enum SysfsError {
    #[error("cannot read {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("cannot write {value:?} to {path}: {reason}")]
    Write { path: PathBuf, value: String, reason: String },
    #[error("{path}: {reason}")]
    Parse { path: PathBuf, reason: String },
    #[error("{0}")]
    Missing(String),
}

/// Reads a sysfs attribute, trimmed.
pub fn read(path: &Path) -> Result<String, SysfsError> {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_owned())
        .map_err(|e| SysfsError::Read { path: path.to_owned(), reason: e.to_string() })
}

/// Reads a sysfs attribute as a number.
pub fn read_num<T: std::str::FromStr>(path: &Path) -> Result<T, SysfsError>
where
    T::Err: std::fmt::Display,
{
    let text = read(path)?;
    text.parse().map_err(|e: T::Err| SysfsError::Parse { path: path.to_owned(), reason: format!("{e}: {text:?}") })
}

/// Writes a sysfs attribute.
pub fn write(path: &Path, value: &str) -> Result<(), SysfsError> {
    std::fs::write(path, value).map_err(|e| SysfsError::Write {
        path: path.to_owned(),
        value: value.to_owned(),
        reason: e.to_string(),
    })
}
