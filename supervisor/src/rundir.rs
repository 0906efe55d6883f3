//! The run directory: a fresh, timestamped folder unless the user names one.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Creates `dir` (and parents) or, if `None`, a fresh `runs/YYYYmmdd-HHMMSS-<label>[-k]`.
pub fn create(dir: Option<&Path>, label: &str) -> std::io::Result<PathBuf> {
    if let Some(d) = dir {
        std::fs::create_dir_all(d)?;
        return Ok(d.to_owned());
    }
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let stamp = utc_stamp(secs);
    for k in 0..1000 {
        let name = if k == 0 {
            format!("{stamp}-{label}")
        } else {
            format!("{stamp}-{label}-{k}")
        };
        let p = Path::new("runs").join(name);
        match std::fs::create_dir_all("runs").and_then(|_| std::fs::create_dir(&p)) {
            Ok(()) => return Ok(p),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other(
        "could not find a fresh run directory name under runs/",
    ))
}

/// `YYYYmmdd-HHMMSS` in UTC (Howard Hinnant's days-to-civil).
fn utc_stamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn utc_stamp_matches_a_known_date() {
        // 2026-12-13 11:35:38 UTC
        assert_eq!(super::utc_stamp(1_797_161_738), "20261213-113538");
    }
}
