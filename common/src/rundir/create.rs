//! Creating a run directory so that a run never overwrites another, and never writes through
//! a link someone planted.
//!
//! * `--out DIR` onto a non-empty directory is refused, naming it; `--force` removes it whole
//!   first (a symbolic link is removed as a link, never followed), so nothing of the old run
//!   stays beside the new one.
//! * Without `--out`, a fresh `runs/YYYYmmdd-HHMMSS-<label>[-k]` is created exclusively.
//! * Every file of a run is created with `O_CREAT | O_EXCL | O_NOFOLLOW` ([`create_new_file`]),
//!   or written to a fresh temporary and renamed into place ([`write_replace`]); a symbolic
//!   link in the run directory is never followed.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Why no run directory could be made.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error(
        "{dir} already holds files (an earlier run?); choose another --out, or add --force to replace it"
    )]
    NotEmpty { dir: PathBuf },
    #[error("{dir} exists and is not a directory")]
    NotADirectory { dir: PathBuf },
    #[error("{dir}: {source}")]
    Io {
        dir: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// Creates the run directory: `dir` if given (new, or an existing empty directory; with
/// `force` an existing one is replaced), else a fresh `runs/<stamp>-<label>[-k]`.
pub fn create_run_dir(
    dir: Option<&Path>,
    label: &str,
    force: bool,
) -> Result<PathBuf, RunDirError> {
    let io_err = |dir: &Path| {
        let dir = dir.to_owned();
        move |source| RunDirError::Io { dir, source }
    };
    if let Some(d) = dir {
        match std::fs::symlink_metadata(d) {
            Ok(meta) => {
                let is_dir = std::fs::metadata(d).map(|m| m.is_dir()).unwrap_or(false);
                let empty = is_dir && std::fs::read_dir(d).map_err(io_err(d))?.next().is_none();
                if !empty {
                    if !force {
                        return Err(if is_dir {
                            RunDirError::NotEmpty { dir: d.to_owned() }
                        } else {
                            RunDirError::NotADirectory { dir: d.to_owned() }
                        });
                    }
                    if meta.is_dir() {
                        std::fs::remove_dir_all(d).map_err(io_err(d))?;
                    } else {
                        // A file or a symbolic link: removed itself, its target untouched.
                        std::fs::remove_file(d).map_err(io_err(d))?;
                    }
                }
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err(d)(e)),
        }
        std::fs::create_dir_all(d).map_err(io_err(d))?;
        return Ok(d.to_owned());
    }
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let stamp = utc_stamp(secs);
    let runs = Path::new("runs");
    std::fs::create_dir_all(runs).map_err(io_err(runs))?;
    for k in 0..1000 {
        let name = if k == 0 {
            format!("{stamp}-{label}")
        } else {
            format!("{stamp}-{label}-{k}")
        };
        let p = runs.join(name);
        match std::fs::create_dir(&p) {
            Ok(()) => return Ok(p),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io_err(&p)(e)),
        }
    }
    Err(RunDirError::Io {
        dir: runs.to_owned(),
        source: io::Error::other("could not find a fresh run directory name"),
    })
}

/// Creates a file that must not exist yet; refuses to follow a symbolic link.
pub fn create_new_file(path: &Path) -> io::Result<File> {
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .mode(0o644)
        .open(path)
        .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))
}

/// Writes a file that must not exist yet.
pub fn write_new_file(path: &Path, bytes: &[u8]) -> io::Result<()> {
    create_new_file(path)?.write_all(bytes)
}

/// Replaces `path` atomically: a fresh temporary beside it, then a rename over it (a rename
/// replaces a link at `path` with the file, it never writes through it).
pub fn write_replace(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    write_new_file(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// `YYYYmmdd-HHMMSS` in UTC (Howard Hinnant's days-to-civil).
pub fn utc_stamp(secs: u64) -> String {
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
    use super::*;

    fn tmp(tag: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("ff-create-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        p
    }

    #[test]
    fn utc_stamp_matches_a_known_date() {
        // 2026-12-13 11:35:38 UTC
        assert_eq!(utc_stamp(1_797_161_738), "20261213-113538");
    }

    #[test]
    fn a_non_empty_directory_is_refused_unless_forced() {
        let t = tmp("force");
        let d = t.join("run");
        assert_eq!(create_run_dir(Some(&d), "x", false).unwrap(), d);
        std::fs::write(d.join("old"), "old run").unwrap();
        let e = create_run_dir(Some(&d), "x", false).unwrap_err();
        assert!(e.to_string().contains(&d.display().to_string()), "{e}");
        assert!(d.join("old").exists(), "the refused run touched nothing");
        create_run_dir(Some(&d), "x", true).unwrap();
        assert!(
            !d.join("old").exists(),
            "--force leaves nothing of the old run"
        );
        let _ = std::fs::remove_dir_all(&t);
    }

    #[test]
    fn forcing_a_link_removes_the_link_not_its_target() {
        let t = tmp("link");
        let target = t.join("precious");
        std::fs::create_dir_all(&target).unwrap();
        std::fs::write(target.join("keep"), "data").unwrap();
        let link = t.join("out");
        std::os::unix::fs::symlink(&target, &link).unwrap();
        create_run_dir(Some(&link), "x", true).unwrap();
        assert!(target.join("keep").exists());
        assert!(std::fs::symlink_metadata(&link).unwrap().is_dir());
        let _ = std::fs::remove_dir_all(&t);
    }

    #[test]
    fn run_files_never_follow_a_planted_link() {
        let t = tmp("nofollow");
        let victim = t.join("victim");
        std::fs::write(&victim, "keep").unwrap();
        let f = t.join("summary.json");
        std::os::unix::fs::symlink(&victim, &f).unwrap();
        assert!(write_new_file(&f, b"x").is_err());
        write_replace(&f, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "new");
        let _ = std::fs::remove_dir_all(&t);
    }
}
