//! The CPU frequency knob through cpufreq: discovery of policies, the `userspace` governor with
//! `scaling_setspeed`, or min/max pinning where `userspace` is not offered, read-back of
//! `scaling_cur_freq`, and restoration of the original governor and limits.

use super::{SysfsError, read, read_num, write};
use crate::units::Khz;
use std::path::{Path, PathBuf};

/// One cpufreq policy as found.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    pub id: u32,
    pub dir: PathBuf,
    pub cpus: Vec<u32>,
    pub affected_cpus: Vec<u32>,
    pub frequencies: Vec<Khz>,
    pub governor: String,
    pub governors: Vec<String>,
}

impl Policy {
    /// Whether the `userspace` governor is offered.
    pub fn userspace(&self) -> bool {
        self.governors.iter().any(|g| g == "userspace")
    }
}

fn cpu_list(text: &str) -> Vec<u32> {
    // "0-3 5" or "0 1 2 3"
    text.split([' ', ','])
        .filter(|t| !t.is_empty())
        .flat_map(|t| match t.split_once('-') {
            Some((a, b)) => match (a.parse::<u32>(), b.parse::<u32>()) {
                (Ok(a), Ok(b)) if a <= b => (a..=b).collect(),
                _ => vec![],
            },
            None => t.parse().into_iter().collect(),
        })
        .collect()
}

/// Steps derived from min/max when `scaling_available_frequencies` is absent: 100 MHz apart.
fn derived_steps(min: u32, max: u32) -> Vec<Khz> {
    let mut v: Vec<Khz> = (0..).map(|i| min + i * 100_000).take_while(|f| *f < max).map(Khz).collect();
    v.push(Khz(max));
    v
}

/// The cpufreq directory under a sysfs root (`/` on a real machine).
pub fn cpufreq_dir(root: &Path) -> PathBuf {
    root.join("sys/devices/system/cpu/cpufreq")
}

/// Every `policyN` under `root`, sorted by N.
pub fn discover(root: &Path) -> Result<Vec<Policy>, SysfsError> {
    let dir = cpufreq_dir(root);
    let entries = std::fs::read_dir(&dir).map_err(|e| SysfsError::Read { path: dir.clone(), reason: e.to_string() })?;
    let mut out = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(id) = name.strip_prefix("policy").and_then(|n| n.parse::<u32>().ok()) else { continue };
        let p = e.path();
        let frequencies = match read(&p.join("scaling_available_frequencies")) {
            Ok(text) => {
                let mut f: Vec<Khz> = text.split_whitespace().filter_map(|t| t.parse().ok()).map(Khz).collect();
                f.sort();
                f.dedup();
                f
            }
            Err(_) => derived_steps(read_num(&p.join("cpuinfo_min_freq"))?, read_num(&p.join("cpuinfo_max_freq"))?),
        };
        out.push(Policy {
            id,
            cpus: cpu_list(&read(&p.join("related_cpus"))?),
            affected_cpus: cpu_list(&read(&p.join("affected_cpus")).unwrap_or_default()),
            frequencies,
            governor: read(&p.join("scaling_governor"))?,
            governors: read(&p.join("scaling_available_governors"))
                .unwrap_or_default()
                .split_whitespace()
                .map(str::to_owned)
                .collect(),
            dir: p,
        });
    }
    out.sort_by_key(|p| p.id);
    Ok(out)
}

/// How the knob sets a frequency.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// `userspace` governor, `scaling_setspeed`.
    Userspace,
    /// `scaling_min_freq` = `scaling_max_freq`.
    Pinned,
}

/// A held cpufreq policy: restored to its original governor and limits when dropped.
#[derive(Debug)]
pub struct Knob {
    policy: Policy,
    mode: Mode,
    original: (String, String, String),
    restored: bool,
}

impl Knob {
    /// Takes over `policy`.
    pub fn open(policy: Policy) -> Result<Knob, SysfsError> {
        let d = &policy.dir;
        let original = (
            read(&d.join("scaling_governor"))?,
            read(&d.join("scaling_min_freq"))?,
            read(&d.join("scaling_max_freq"))?,
        );
        let mode = if policy.userspace() {
            write(&d.join("scaling_governor"), "userspace")?;
            Mode::Userspace
        } else {
            Mode::Pinned
        };
        Ok(Knob { policy, mode, original, restored: false })
    }

    /// How frequencies are set.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The policy's frequency table.
    pub fn frequencies(&self) -> &[Khz] {
        &self.policy.frequencies
    }

    /// Sets `f`; returns the read-back `scaling_cur_freq` when it differs.
    pub fn set(&mut self, f: Khz) -> Result<Option<Khz>, SysfsError> {
        let d = &self.policy.dir;
        let v = f.0.to_string();
        match self.mode {
            Mode::Userspace => write(&d.join("scaling_setspeed"), &v)?,
            Mode::Pinned => {
                // The kernel refuses min > max: raise max first when going up, lower min first when going down.
                let current_max: u32 = read_num(&d.join("scaling_max_freq"))?;
                if f.0 >= current_max {
                    write(&d.join("scaling_max_freq"), &v)?;
                    write(&d.join("scaling_min_freq"), &v)?;
                } else {
                    write(&d.join("scaling_min_freq"), &v)?;
                    write(&d.join("scaling_max_freq"), &v)?;
                }
            }
        }
        let cur: u32 = read_num(&d.join("scaling_cur_freq"))?;
        Ok((cur != f.0).then_some(Khz(cur)))
    }

    /// Puts the original governor and limits back (also done on drop).
    pub fn restore(&mut self) -> Result<(), SysfsError> {
        if self.restored {
            return Ok(());
        }
        let d = &self.policy.dir;
        let (gov, min, max) = &self.original;
        // Widen first so that either order of the limits is accepted.
        write(&d.join("scaling_max_freq"), max)?;
        write(&d.join("scaling_min_freq"), min)?;
        write(&d.join("scaling_max_freq"), max)?;
        write(&d.join("scaling_governor"), gov)?;
        self.restored = true;
        Ok(())
    }
}

impl Drop for Knob {
    fn drop(&mut self) {
        if let Err(e) = self.restore() {
            tracing::error!(error = %e, "cpufreq not restored");
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A fake policy directory.
    pub fn fake_policy(root: &Path, id: u32, freqs: Option<&[u32]>, governors: &str, governor: &str) -> PathBuf {
        let d = cpufreq_dir(root).join(format!("policy{id}"));
        std::fs::create_dir_all(&d).expect("dir");
        let w = |n: &str, v: &str| std::fs::write(d.join(n), format!("{v}\n")).expect("write");
        if let Some(f) = freqs {
            w("scaling_available_frequencies", &f.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" "));
        }
        w("cpuinfo_min_freq", "345600");
        w("cpuinfo_max_freq", "2035200");
        w("related_cpus", "0-3");
        w("affected_cpus", "0 1 2 3");
        w("scaling_available_governors", governors);
        w("scaling_governor", governor);
        w("scaling_min_freq", "345600");
        w("scaling_max_freq", "2035200");
        w("scaling_cur_freq", "2035200");
        w("scaling_setspeed", "<unsupported>");
        d
    }

    #[test]
    fn discovers_policies_and_sets_through_userspace_then_restores() {
        let t = tempfile::tempdir().expect("dir");
        let d = fake_policy(
            t.path(),
            0,
            Some(&[345_600, 2_035_200, 1_267_200]),
            "schedutil userspace performance",
            "schedutil",
        );
        fake_policy(t.path(), 4, None, "schedutil", "schedutil");
        let ps = discover(t.path()).expect("found");
        assert_eq!(ps.len(), 2);
        assert_eq!(ps[0].cpus, [0, 1, 2, 3]);
        assert_eq!(ps[0].frequencies, [Khz(345_600), Khz(1_267_200), Khz(2_035_200)]);
        assert!(ps[0].userspace() && !ps[1].userspace());
        assert_eq!(ps[1].frequencies.first(), Some(&Khz(345_600)), "derived from cpuinfo min/max");
        assert_eq!(ps[1].frequencies.last(), Some(&Khz(2_035_200)));
        let mut k = Knob::open(ps[0].clone()).expect("open");
        assert_eq!(k.mode(), Mode::Userspace);
        assert_eq!(read(&d.join("scaling_governor")).expect("gov"), "userspace");
        // The fake kernel does not follow: the mismatch is reported.
        assert_eq!(k.set(Khz(1_267_200)).expect("set"), Some(Khz(2_035_200)));
        assert_eq!(read(&d.join("scaling_setspeed")).expect("speed"), "1267200");
        drop(k);
        assert_eq!(read(&d.join("scaling_governor")).expect("gov"), "schedutil", "original governor back");
    }

    #[test]
    fn without_userspace_it_pins_min_and_max_in_a_safe_order() {
        let t = tempfile::tempdir().expect("dir");
        let d = fake_policy(t.path(), 0, Some(&[345_600, 1_267_200, 2_035_200]), "schedutil performance", "schedutil");
        let mut k = Knob::open(discover(t.path()).expect("found").remove(0)).expect("open");
        assert_eq!(k.mode(), Mode::Pinned);
        std::fs::write(d.join("scaling_cur_freq"), "1267200\n").expect("kernel");
        assert_eq!(k.set(Khz(1_267_200)).expect("set"), None, "read back matches");
        assert_eq!(read(&d.join("scaling_min_freq")).expect("min"), "1267200");
        assert_eq!(read(&d.join("scaling_max_freq")).expect("max"), "1267200");
        k.restore().expect("restore");
        assert_eq!(read(&d.join("scaling_min_freq")).expect("min"), "345600");
        assert_eq!(read(&d.join("scaling_max_freq")).expect("max"), "2035200");
    }

    #[test]
    fn a_read_only_knob_is_an_error_naming_the_path_and_the_policy_is_still_restored() {
        let t = tempfile::tempdir().expect("dir");
        let d = fake_policy(t.path(), 0, Some(&[345_600, 2_035_200]), "userspace", "schedutil");
        // A directory in place of the attribute refuses writes even to root, like a read-only knob.
        std::fs::remove_file(d.join("scaling_setspeed")).expect("rm");
        std::fs::create_dir(d.join("scaling_setspeed")).expect("dir");
        let mut k = Knob::open(discover(t.path()).expect("found").remove(0)).expect("open");
        let err = k.set(Khz(345_600)).expect_err("read-only").to_string();
        assert!(err.contains("policy0/scaling_setspeed") && err.contains("345600"), "{err}");
        drop(k);
        assert_eq!(read(&d.join("scaling_governor")).expect("gov"), "schedutil");
    }

    #[test]
    fn a_missing_file_is_an_error_naming_the_path() {
        let t = tempfile::tempdir().expect("dir");
        let d = fake_policy(t.path(), 0, None, "userspace", "schedutil");
        std::fs::remove_file(d.join("related_cpus")).expect("rm");
        let err = discover(t.path()).expect_err("missing").to_string();
        assert!(err.contains("policy0/related_cpus"), "{err}");
        let err = discover(&t.path().join("nowhere")).expect_err("no tree").to_string();
        assert!(err.contains("nowhere/sys/devices/system/cpu/cpufreq"), "{err}");
    }
}
