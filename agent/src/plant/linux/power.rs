//! Power meters on sysfs, each in its own units: Jetson TX2-era INA3221 over IIO (`rail_name_N`,
//! `in_powerN_input` in mW), Jetson Xavier/Orin INA3221 over hwmon (`inK_label`, `inK_input` mV x
//! `currK_input` mA), Intel RAPL powercap (`energy_uj`, wrapping at `max_energy_range_uj`, power by
//! differencing), and generic hwmon `powerN_input` (uW).

use super::{SysfsError, read, read_num};
use crate::units::Watts;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Where a rail's reading comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// `in_powerN_input`, milliwatts.
    IioIna3221 { power: PathBuf },
    /// `inK_input` millivolts times `currK_input` milliamps.
    HwmonIna3221 { volts: PathBuf, amps: PathBuf },
    /// `energy_uj` microjoules, wrapping at `max`.
    Rapl { energy: PathBuf, max: u64 },
    /// `powerN_input`, microwatts.
    HwmonPower { power: PathBuf },
}

impl Source {
    /// A short name for listings.
    pub fn kind(&self) -> &'static str {
        match self {
            Source::IioIna3221 { .. } => "iio-ina3221",
            Source::HwmonIna3221 { .. } => "hwmon-ina3221",
            Source::Rapl { .. } => "rapl",
            Source::HwmonPower { .. } => "hwmon",
        }
    }
}

/// One power rail.
#[derive(Debug, Clone, PartialEq)]
pub struct Rail {
    pub label: String,
    pub source: Source,
    last_energy: Option<u64>,
}

fn glob(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect();
    v.sort();
    v
}

/// Every rail found under the sysfs root.
pub fn discover(root: &Path) -> Vec<Rail> {
    let mut rails = Vec::new();
    // TX2: /sys/bus/i2c/drivers/ina3221x/*/iio:device*/rail_name_N
    for dev in glob(&root.join("sys/bus/i2c/drivers/ina3221x"), "").into_iter().flat_map(|d| glob(&d, "iio:device")) {
        for name in glob(&dev, "rail_name_") {
            let n = name
                .file_name()
                .map(|f| f.to_string_lossy().trim_start_matches("rail_name_").to_owned())
                .unwrap_or_default();
            if let Ok(label) = read(&name) {
                rails.push(Rail {
                    label,
                    source: Source::IioIna3221 { power: dev.join(format!("in_power{n}_input")) },
                    last_energy: None,
                });
            }
        }
    }
    // Orin/Xavier and generic hwmon: /sys/class/hwmon/hwmon*/
    for h in glob(&root.join("sys/class/hwmon"), "hwmon") {
        let chip = read(&h.join("name")).unwrap_or_default();
        for label_path in glob(&h, "in") {
            let f = label_path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
            let Some(k) = f.strip_prefix("in").and_then(|r| r.strip_suffix("_label")) else { continue };
            if (chip.starts_with("ina3221") || h.join(format!("curr{k}_input")).exists())
                && let Ok(label) = read(&label_path)
            {
                rails.push(Rail {
                    label,
                    source: Source::HwmonIna3221 {
                        volts: h.join(format!("in{k}_input")),
                        amps: h.join(format!("curr{k}_input")),
                    },
                    last_energy: None,
                });
            }
        }
        for p in glob(&h, "power") {
            let f = p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
            let Some(n) = f.strip_prefix("power").and_then(|r| r.strip_suffix("_input")) else { continue };
            let label = read(&h.join(format!("power{n}_label"))).unwrap_or_else(|_| format!("{chip} power{n}"));
            rails.push(Rail { label, source: Source::HwmonPower { power: p.clone() }, last_energy: None });
        }
    }
    // RAPL: /sys/class/powercap/intel-rapl:*
    for z in glob(&root.join("sys/class/powercap"), "intel-rapl:") {
        if let (Ok(label), Ok(max)) = (read(&z.join("name")), read_num::<u64>(&z.join("max_energy_range_uj"))) {
            rails.push(Rail { label, source: Source::Rapl { energy: z.join("energy_uj"), max }, last_energy: None });
        }
    }
    rails
}

impl Rail {
    /// Power now; for RAPL the mean over `dt` since the previous call (the first call primes it
    /// and returns `None`).
    pub fn read(&mut self, dt: Duration) -> Result<Option<Watts>, SysfsError> {
        Ok(match &self.source {
            Source::IioIna3221 { power } => Some(Watts(read_num::<f64>(power)? / 1e3)),
            Source::HwmonIna3221 { volts, amps } => Some(Watts(read_num::<f64>(volts)? * read_num::<f64>(amps)? / 1e6)),
            Source::HwmonPower { power } => Some(Watts(read_num::<f64>(power)? / 1e6)),
            Source::Rapl { energy, max } => {
                let now: u64 = read_num(energy)?;
                let prev = self.last_energy.replace(now);
                match prev {
                    None => None,
                    Some(_) if dt.is_zero() => None,
                    Some(p) => {
                        // The counter wraps at max_energy_range_uj.
                        let delta = if now >= p { now - p } else { max - p + now };
                        Some(Watts(delta as f64 / 1e6 / dt.as_secs_f64()))
                    }
                }
            }
        })
    }
}

/// The rail labelled `label`, or an error listing what exists.
pub fn by_label(rails: &[Rail], label: &str) -> Result<Rail, SysfsError> {
    rails.iter().find(|r| r.label == label).cloned().ok_or_else(|| {
        SysfsError::Missing(format!(
            "no power rail labelled {label:?} (found: {})",
            rails.iter().map(|r| r.label.as_str()).collect::<Vec<_>>().join(", ")
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn put(path: &Path, v: &str) {
        std::fs::create_dir_all(path.parent().expect("parent")).expect("dir");
        std::fs::write(path, format!("{v}\n")).expect("write");
    }

    #[test]
    fn tx2_iio_rails_are_milliwatts() {
        let t = tempfile::tempdir().expect("dir");
        let dev = t.path().join("sys/bus/i2c/drivers/ina3221x/0-0040/iio:device0");
        put(&dev.join("rail_name_0"), "VDD_SYS_GPU");
        put(&dev.join("in_power0_input"), "152");
        put(&dev.join("rail_name_1"), "VDD_SYS_CPU");
        put(&dev.join("in_power1_input"), "1520");
        let rails = discover(t.path());
        let mut cpu = by_label(&rails, "VDD_SYS_CPU").expect("cpu rail");
        assert_eq!(cpu.source.kind(), "iio-ina3221");
        assert_eq!(cpu.read(Duration::ZERO).expect("read"), Some(Watts(1.52)));
        let err = by_label(&rails, "VDD_IN").expect_err("absent").to_string();
        assert!(err.contains("VDD_SYS_CPU") && err.contains("VDD_SYS_GPU"), "{err}");
    }

    #[test]
    fn orin_hwmon_rails_are_millivolts_times_milliamps() {
        let t = tempfile::tempdir().expect("dir");
        let h = t.path().join("sys/class/hwmon/hwmon3");
        put(&h.join("name"), "ina3221");
        put(&h.join("in1_label"), "VDD_CPU_CV");
        put(&h.join("in1_input"), "5000");
        put(&h.join("curr1_input"), "400");
        let mut r = by_label(&discover(t.path()), "VDD_CPU_CV").expect("rail");
        assert_eq!(r.source.kind(), "hwmon-ina3221");
        assert_eq!(r.read(Duration::ZERO).expect("read"), Some(Watts(2.0)));
    }

    #[test]
    fn rapl_differences_energy_across_a_wrap() {
        let t = tempfile::tempdir().expect("dir");
        let z = t.path().join("sys/class/powercap/intel-rapl:0");
        put(&z.join("name"), "package-0");
        put(&z.join("max_energy_range_uj"), "1000000");
        put(&z.join("energy_uj"), "900000");
        let mut r = by_label(&discover(t.path()), "package-0").expect("rail");
        assert_eq!(r.read(Duration::from_secs(1)).expect("prime"), None);
        put(&z.join("energy_uj"), "400000"); // wrapped: 100,000 + 400,000 uJ in 0.5 s
        let w = r.read(Duration::from_millis(500)).expect("read").expect("power");
        assert!((w.0 - 1.0).abs() < 1e-9, "{w:?}");
    }

    #[test]
    fn generic_hwmon_power_is_microwatts_and_unreadable_values_name_the_path() {
        let t = tempfile::tempdir().expect("dir");
        let h = t.path().join("sys/class/hwmon/hwmon0");
        put(&h.join("name"), "acpi_power");
        put(&h.join("power1_input"), "7500000");
        let mut r = discover(t.path()).into_iter().find(|r| r.source.kind() == "hwmon").expect("rail");
        assert_eq!(r.read(Duration::ZERO).expect("read"), Some(Watts(7.5)));
        put(&h.join("power1_input"), "garbage");
        let err = r.read(Duration::ZERO).expect_err("garbage").to_string();
        assert!(err.contains("hwmon0/power1_input"), "{err}");
        std::fs::remove_file(h.join("power1_input")).expect("rm");
        assert!(r.read(Duration::ZERO).expect_err("gone").to_string().contains("power1_input"));
    }
}
