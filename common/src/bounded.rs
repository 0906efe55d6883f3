//! The one way firefleet reads a file it did not just write: a run directory's files (which
//! may come from elsewhere), a scenario, a fault plan, a fuel map, an eval's list.
//!
//! A size taken from the path (`metadata`, `symlink_metadata`) says nothing of what a read
//! will return: a link to `/dev/zero` is a few bytes long and reads for ever, a FIFO blocks the
//! open until someone writes. So the file is opened first (without blocking, never for
//! writing), the *opened* file is `fstat`ed, anything that is not a regular file is refused,
//! and at most `cap` bytes are read whatever the size said.

use std::fs::{File, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;

/// Opens `path` for reading if it is a regular file of at most `cap` bytes (a link is
/// followed to what it names, and that is what is checked).
pub fn open_regular(path: &Path, cap: u64) -> io::Result<File> {
    let f = OpenOptions::new()
        .read(true)
        // A FIFO's open would wait for a writer; a regular file ignores the flag.
        .custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC | libc::O_NOCTTY)
        .open(path)?;
    let meta = f.metadata()?;
    if !meta.file_type().is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "not a regular file",
        ));
    }
    if meta.len() > cap {
        return Err(too_large(cap));
    }
    Ok(f)
}

fn too_large(cap: u64) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("larger than allowed (at most {cap} bytes)"),
    )
}

/// The bytes of `path`, a regular file of at most `cap` bytes ([`open_regular`]); a file that
/// grows past `cap` while it is read is refused too.
pub fn read(path: &Path, cap: u64) -> io::Result<Vec<u8>> {
    read_with_mode(path, cap).map(|(b, _)| b)
}

/// [`read`], with the file's permission bits (`st_mode & 0o777`): a copy of the file (a fuel
/// map into a run directory) keeps them, so a private file does not become readable to all.
pub fn read_with_mode(path: &Path, cap: u64) -> io::Result<(Vec<u8>, u32)> {
    use std::os::unix::fs::MetadataExt;
    let f = open_regular(path, cap)?;
    let mode = f.metadata()?.mode() & 0o777;
    let mut out = Vec::new();
    f.take(cap.saturating_add(1)).read_to_end(&mut out)?;
    if out.len() as u64 > cap {
        return Err(too_large(cap));
    }
    Ok((out, mode))
}

/// [`read`] as UTF-8 text.
pub fn read_to_string(path: &Path, cap: u64) -> io::Result<String> {
    String::from_utf8(read(path, cap)?)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "not UTF-8 text"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(tag: &str) -> std::path::PathBuf {
        let p = std::env::temp_dir().join(format!("ff-bounded-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        p
    }

    #[test]
    fn a_link_to_dev_zero_a_fifo_a_directory_and_a_large_file_are_refused_at_once() {
        let t = tmp("hostile");
        let zero = t.join("zero");
        std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
        let e = read(&zero, 1 << 20).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        let fifo = t.join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo on a path in our own temporary directory.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        assert!(
            read(&fifo, 1 << 20).is_err(),
            "a FIFO must not block or be read"
        );
        assert!(read(&t, 1 << 20).is_err());
        let big = t.join("big");
        std::fs::write(&big, vec![b'x'; 101]).unwrap();
        assert!(
            read(&big, 100)
                .unwrap_err()
                .to_string()
                .contains("100 bytes")
        );
        assert_eq!(read(&big, 101).unwrap().len(), 101);
        let link = t.join("link");
        std::os::unix::fs::symlink(&big, &link).unwrap();
        assert_eq!(read_to_string(&link, 200).unwrap().len(), 101);
        let _ = std::fs::remove_dir_all(&t);
    }
}
