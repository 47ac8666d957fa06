//! One epwd per status socket.

use anyhow::{Context, Result};
use std::path::Path;

/// One epwd per status socket: an exclusive `flock` on `<socket>.lock`,
/// taken before anything touches the bus and held for the process's life
/// (the kernel drops it when the process ends, however it ends). A second
/// instance is refused here, before its scan cycle sends a single command;
/// it used to remove the first one's live socket and drive beside it.
pub fn acquire_instance_lock(socket: &Path) -> Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    use std::os::unix::io::AsRawFd;
    if let Some(dir) = socket.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut name = socket.as_os_str().to_os_string();
    name.push(".lock");
    let path = std::path::PathBuf::from(name);
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .mode(0o600)
        .open(&path)
        .with_context(|| format!("cannot open the instance lock {}", path.display()))?;
    // SAFETY: flock on a descriptor we own.
    let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r != 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
            anyhow::bail!("another epwd is running on {} (it holds {}): refusing to drive beside it", socket.display(), path.display());
        }
        return Err(e).with_context(|| format!("cannot lock {}", path.display()));
    }
    Ok(f)
}
