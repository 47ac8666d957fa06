//! Who may ask what of the status socket. The socket is open to every
//! local user (`0666` in a `0755` directory), so that a refusal is epwd's,
//! said in words, counted and journalled, not a bare `EACCES` from the
//! kernel; epwd reads each connection's credentials from the kernel
//! (`SO_PEERCRED` for the user and primary group, `SO_PEERGROUPS` for the
//! supplementary groups, both as they were at `connect`) and judges each
//! command by what it needs:
//!
//! - **read** (`status`, `metrics`, `faults`): root, epwd's own user, or a
//!   member of `[service] status_group` (`epwd-status`) or `control_group`;
//! - **control** (`reset`, `profile`, `reload`): root, epwd's own user, or
//!   a member of `[service] control_group` (`epwd-control`).
//!
//! A group named in the file that does not exist on the machine admits
//! nobody (said at start); `""` switches that group off.

use std::os::fd::AsRawFd;

/// What a command needs of its caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// Reads the chair's state.
    Read,
    /// Changes what the chair does.
    Control,
}

impl Need {
    /// Its name in a refusal.
    pub fn name(self) -> &'static str {
        match self {
            Need::Read => "read",
            Need::Control => "control",
        }
    }
}

/// The credentials of a connection's peer, as the kernel gave them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    /// The user.
    pub uid: u32,
    /// The primary group.
    pub gid: u32,
    /// The supplementary groups.
    pub groups: Vec<u32>,
    /// The process (0 when unknown).
    pub pid: i32,
}

impl Peer {
    /// Whether the peer is in group `gid` (primary or supplementary).
    pub fn in_group(&self, gid: u32) -> bool {
        self.gid == gid || self.groups.contains(&gid)
    }
}

/// The peer of a connected Unix stream (`SO_PEERCRED`, `SO_PEERGROUPS`).
pub fn peer_of(fd: &impl AsRawFd) -> std::io::Result<Peer> {
    let fd = fd.as_raw_fd();
    let mut cred = libc::ucred { pid: 0, uid: u32::MAX, gid: u32::MAX };
    let mut len = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: getsockopt writes at most `len` bytes into `cred`, which is that size.
    let r = unsafe { libc::getsockopt(fd, libc::SOL_SOCKET, libc::SO_PEERCRED, (&raw mut cred).cast(), &mut len) };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let mut groups = vec![0u32; 64];
    loop {
        let mut len = (groups.len() * 4) as libc::socklen_t;
        // SAFETY: as above, into a buffer of `len` bytes.
        let r = unsafe { libc::getsockopt(fd, libc::SOL_SOCKET, libc::SO_PEERGROUPS, groups.as_mut_ptr().cast(), &mut len) };
        if r == 0 {
            groups.truncate(len as usize / 4);
            break;
        }
        let e = std::io::Error::last_os_error();
        // ERANGE: the buffer was short; `len` says how long it must be.
        if e.raw_os_error() == Some(libc::ERANGE) && (len as usize) / 4 > groups.len() && groups.len() < 65536 {
            groups.resize(len as usize / 4, 0);
            continue;
        }
        return Err(e);
    }
    Ok(Peer { uid: cred.uid, gid: cred.gid, groups, pid: cred.pid })
}

/// A group's id by name (`getgrnam_r`), `None` when there is none.
pub fn group_id(name: &str) -> Option<u32> {
    let c = std::ffi::CString::new(name).ok()?;
    let mut buf = vec![0u8; 16384];
    // SAFETY: a zeroed `group` is a valid out-parameter; getgrnam_r fills it
    // with pointers into `buf`, which outlives the call, and sets `result`.
    let mut grp: libc::group = unsafe { std::mem::zeroed() };
    let mut result: *mut libc::group = std::ptr::null_mut();
    // SAFETY: every pointer is valid for the call; buf's length is passed.
    let r = unsafe { libc::getgrnam_r(c.as_ptr(), &mut grp, buf.as_mut_ptr().cast(), buf.len(), &mut result) };
    (r == 0 && !result.is_null()).then_some(grp.gr_gid)
}

/// One group of the policy: its name and its id on this machine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Group {
    /// The name in the configuration (`""`: off).
    pub name: String,
    /// Its id, `None` when the machine has no such group.
    pub gid: Option<u32>,
}

impl Group {
    fn resolve(name: &str) -> Group {
        Group { name: name.to_string(), gid: if name.is_empty() { None } else { group_id(name) } }
    }
}

/// Who may read and who may control.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Policy {
    /// epwd's own user (always admitted, as root is).
    pub daemon_uid: u32,
    /// May read.
    pub status: Group,
    /// May read and control.
    pub control: Group,
}

impl Policy {
    /// The policy for these group names, resolved now; with what is amiss
    /// (a named group the machine does not have).
    pub fn new(status_group: &str, control_group: &str) -> (Policy, Vec<String>) {
        // SAFETY: geteuid has no preconditions.
        let daemon_uid = unsafe { libc::geteuid() };
        let p = Policy { daemon_uid, status: Group::resolve(status_group), control: Group::resolve(control_group) };
        let mut warnings = Vec::new();
        for (key, g) in [("status_group", &p.status), ("control_group", &p.control)] {
            if !g.name.is_empty() && g.gid.is_none() {
                warnings.push(format!("[service] {key} = {:?}: no such group on this machine; it admits nobody", g.name));
            }
        }
        (p, warnings)
    }

    /// Whether `peer` may do what `need` asks; else the refusal's words.
    pub fn allows(&self, peer: &Peer, need: Need, command: &str) -> Result<(), String> {
        if peer.uid == 0 || peer.uid == self.daemon_uid {
            return Ok(());
        }
        let member = |g: &Group| g.gid.is_some_and(|id| peer.in_group(id));
        let ok = match need {
            Need::Read => member(&self.status) || member(&self.control),
            Need::Control => member(&self.control),
        };
        if ok {
            return Ok(());
        }
        let who = |g: &Group| if g.name.is_empty() { None } else { Some(format!("group {}", g.name)) };
        let groups: Vec<String> = match need {
            Need::Read => [who(&self.status), who(&self.control)].into_iter().flatten().collect(),
            Need::Control => who(&self.control).into_iter().collect(),
        };
        let by = if groups.is_empty() { "root or epwd's user".to_string() } else { format!("root or {}", groups.join(" or ")) };
        Err(format!("permission denied: `{command}` {} the chair and needs {by} (uid {} is not)", verb(need), peer.uid))
    }
}

fn verb(need: Need) -> &'static str {
    match need {
        Need::Read => "reads",
        Need::Control => "controls",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy() -> Policy {
        Policy {
            daemon_uid: 990,
            status: Group { name: "epwd-status".into(), gid: Some(900) },
            control: Group { name: "epwd-control".into(), gid: Some(901) },
        }
    }

    fn peer(uid: u32, gid: u32, groups: &[u32]) -> Peer {
        Peer { uid, gid, groups: groups.to_vec(), pid: 1 }
    }

    #[test]
    fn each_command_needs_its_group() {
        let p = policy();
        for (who, read, control) in [
            (peer(0, 0, &[]), true, true),
            (peer(990, 990, &[]), true, true),
            (peer(1000, 1000, &[900]), true, false),
            (peer(1001, 901, &[]), true, true),
            (peer(1002, 1002, &[5, 901]), true, true),
            (peer(1003, 1003, &[5, 6]), false, false),
        ] {
            assert_eq!(p.allows(&who, Need::Read, "status").is_ok(), read, "{who:?}");
            assert_eq!(p.allows(&who, Need::Control, "reset").is_ok(), control, "{who:?}");
        }
        let e = p.allows(&peer(1003, 1003, &[]), Need::Control, "reset").unwrap_err();
        assert_eq!(e, "permission denied: `reset` controls the chair and needs root or group epwd-control (uid 1003 is not)");
        let e = p.allows(&peer(1003, 1003, &[]), Need::Read, "status").unwrap_err();
        assert!(e.contains("group epwd-status or group epwd-control"), "{e}");
        // A group the machine lacks admits nobody; "" switches it off.
        let off = Policy { status: Group { name: "".into(), gid: None }, control: Group { name: "x".into(), gid: None }, ..policy() };
        let e = off.allows(&peer(1000, 900, &[900, 901]), Need::Read, "status").unwrap_err();
        assert!(e.contains("needs root or group x"), "{e}");
    }

    #[test]
    fn the_kernel_names_the_peer_and_groups_resolve() {
        let (a, b) = std::os::unix::net::UnixStream::pair().unwrap();
        let p = peer_of(&a).unwrap();
        // SAFETY: no preconditions.
        let (uid, gid) = unsafe { (libc::geteuid(), libc::getegid()) };
        assert_eq!((p.uid, p.gid, p.pid), (uid, gid, std::process::id() as i32));
        // SAFETY: getgroups with 0 returns the count.
        let n = unsafe { libc::getgroups(0, std::ptr::null_mut()) };
        assert_eq!(p.groups.len(), n as usize, "{p:?}");
        drop(b);
        assert_eq!(group_id("root"), Some(0));
        assert_eq!(group_id("no-such-group-epw"), None);
        let (_, w) = Policy::new("no-such-group-epw", "");
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].contains("status_group"));
    }
}
