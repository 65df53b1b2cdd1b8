//! Group access to this process's iceoryx2 files, so a daemon and its subscribers may run as
//! different users.
//!
//! iceoryx2 0.10 creates every file owner-only (shared memory in `/dev/shm` 0600, static
//! configs 0400, event sockets 0600, directories 0750) and offers no config option for more;
//! the only alternative it ships, the `dev_permissions` feature, makes everything
//! world-writable. `umask` cannot help (it only removes bits) and neither can a default ACL
//! (the 0600 create mode masks it). So each participant, right after iceoryx2 created its
//! resources, hands exactly those files to one group: it owns them, so it may `fchown` them to a
//! group it belongs to and `fchmod` them. The group gets what the owner has, except that the
//! publisher's data segment (payload memory) is group read-only, since subscribers map it
//! read-only. "Others" never get anything.
//!
//! Which files are "ours" follows from iceoryx2's naming: every file name carries the id of the
//! node, port or service it belongs to (e.g. `iox2_<type>_<publisher id>.data`,
//! `<publisher id>_<subscriber id>.connection`, `services/iox2_<service hash>.service`,
//! `nodes/<node id>/…`), and we only touch files owned by our effective uid whose name has one
//! of our ids as a `_`/`.`-separated token.
//!
//! The directories (`<root>`, `<root>/nodes`, `<root>/services`) must let group members create
//! entries: they get mode 2770 (setgid, so new files inherit the group). A setgid root
//! directory is also how subscribers find the group without configuration
//! ([`GroupSharing::Auto`]).

use std::ffi::CString;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use rustix::fs::{AtFlags, CWD, FileType, Mode, OFlags};
use rustix::process::{Gid, Uid};

use crate::service::ShmError;

/// Where POSIX shared memory objects live on Linux (iceoryx2 ignores its root path for them).
pub const SHM_DIR: &str = "/dev/shm";

/// Whether, and with which group, this process shares its iceoryx2 files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GroupSharing {
    /// Owner-only, iceoryx2's default: only processes of the same user can connect.
    Off,
    /// Share with the group of the iceoryx2 root directory if that directory is setgid and we
    /// are a member of its group or root (the layout `wifiloc.tmpfiles` creates); otherwise
    /// `Off`.
    #[default]
    Auto,
    /// Share with this group id; we must be a member.
    Group(u32),
}

impl GroupSharing {
    /// Parses the operator's setting: `"off"`, `"auto"`, a group name or a numeric gid.
    pub fn parse(s: &str) -> Result<GroupSharing, ShmError> {
        match s.trim() {
            "off" | "none" | "" => Ok(GroupSharing::Off),
            "auto" => Ok(GroupSharing::Auto),
            name => lookup_group(name).map(GroupSharing::Group),
        }
    }

    /// Decides the group for a node with `config`: `None` = owner-only. Fails when an explicit
    /// group is one we are not a member of (we could not hand files to it).
    pub fn resolve(self, config: &Config) -> Result<Option<u32>, ShmError> {
        match self {
            GroupSharing::Off => Ok(None),
            GroupSharing::Group(gid) => {
                if is_member(gid) {
                    Ok(Some(gid))
                } else {
                    Err(ShmError::NotMember { gid })
                }
            }
            GroupSharing::Auto => {
                let root = root_path(config);
                let Ok(st) = rustix::fs::stat(&root) else {
                    return Ok(None);
                };
                let setgid = st.st_mode & Mode::SGID.bits() != 0;
                Ok((setgid && is_member(st.st_gid)).then_some(st.st_gid))
            }
        }
    }
}

/// Resolves a group name (or a numeric gid) through the system's group database.
pub fn lookup_group(name: &str) -> Result<u32, ShmError> {
    if let Ok(gid) = name.parse::<u32>() {
        return Ok(gid);
    }
    let not_found = || ShmError::NoSuchGroup {
        name: name.to_owned(),
    };
    let cname = CString::new(name).map_err(|_| not_found())?;
    let mut buf = vec![0 as libc::c_char; 4096];
    loop {
        // SAFETY: `grp` and `result` are valid out-pointers, `buf` outlives the call and its
        // length is passed; we only read `gr_gid`, a plain integer, from the result.
        let mut grp: libc::group = unsafe { std::mem::zeroed() };
        let mut result: *mut libc::group = std::ptr::null_mut();
        let rc = unsafe {
            libc::getgrnam_r(
                cname.as_ptr(),
                &mut grp,
                buf.as_mut_ptr(),
                buf.len(),
                &mut result,
            )
        };
        if rc == libc::ERANGE && buf.len() < (1 << 20) {
            buf.resize(buf.len() * 2, 0);
            continue;
        }
        if rc != 0 || result.is_null() {
            return Err(not_found());
        }
        return Ok(grp.gr_gid);
    }
}

/// True if our effective or a supplementary group is `gid`, or we are root (who may give files
/// to any group: `sudo wifiloc watch` must share like a member, or the daemon cannot reach it).
fn is_member(gid: u32) -> bool {
    rustix::process::geteuid().is_root()
        || rustix::process::getegid().as_raw() == gid
        || rustix::process::getgroups()
            .map(|gs| gs.iter().any(|g| g.as_raw() == gid))
            .unwrap_or(false)
}

/// iceoryx2's root directory for `config` (node and service registry, event sockets).
pub fn root_path(config: &Config) -> PathBuf {
    PathBuf::from(config.global.root_path().to_string())
}

/// Fails with a message naming the directory and the group to join when this process cannot
/// use the iceoryx2 root directory (typically: the directory is 2770 for the daemon's group and
/// we are not in it). Checked before iceoryx2 tries, whose own error says only "insufficient
/// permissions".
pub fn check_root_access(config: &Config) -> Result<(), ShmError> {
    let root = root_path(config);
    let st = match rustix::fs::stat(&root) {
        Ok(st) => st,
        // iceoryx2 creates it; a missing parent is reported by iceoryx2 itself.
        Err(_) => return Ok(()),
    };
    let access =
        rustix::fs::Access::READ_OK | rustix::fs::Access::WRITE_OK | rustix::fs::Access::EXEC_OK;
    // effective ids, like the later open()s
    if rustix::fs::accessat(CWD, &root, access, AtFlags::EACCESS).is_ok() {
        return Ok(());
    }
    Err(ShmError::RootAccess {
        path: root,
        owner: st.st_uid,
        gid: st.st_gid,
        mode: st.st_mode & 0o7777,
    })
}

/// One directory the scan visits and how deep below it files may belong to us.
struct ScanDir {
    path: PathBuf,
    /// Only entries starting with this (the iceoryx2 prefix) are considered (for /dev/shm).
    name_prefix: Option<String>,
    depth: u32,
}

/// Hands our iceoryx2 files to a group; built once per node with its config.
#[derive(Debug, Clone)]
pub struct GroupShare {
    gid: u32,
    root: PathBuf,
    prefix: String,
    data_suffix: String,
}

impl GroupShare {
    /// A sharer for files of nodes using `config`, giving them to group `gid`.
    pub fn new(config: &Config, gid: u32) -> GroupShare {
        GroupShare {
            gid,
            root: root_path(config),
            prefix: config.global.prefix.to_string(),
            data_suffix: config.global.service.data_segment_suffix.to_string(),
        }
    }

    /// The group the files are given to.
    pub fn gid(&self) -> u32 {
        self.gid
    }

    /// Creates (or, when ours, fixes) `<root>`, `<root>/nodes` and `<root>/services` as 2770
    /// with our group, so members can add their node and service files. Directories someone else
    /// owns are left alone (they are that owner's to fix; tmpfiles creates them right).
    pub fn prepare_dirs(&self, config: &Config) -> Result<(), ShmError> {
        let dirs = [
            self.root.clone(),
            self.root.join(config.global.node.directory.to_string()),
            self.root.join(config.global.service.directory.to_string()),
        ];
        for dir in dirs {
            match rustix::fs::mkdir(&dir, Mode::from_raw_mode(0o2770)) {
                Ok(()) | Err(rustix::io::Errno::EXIST) => {}
                Err(e) => {
                    return Err(ShmError::Share {
                        path: dir,
                        detail: format!("cannot create directory: {e}"),
                    });
                }
            }
            let fd = open_path(CWD, &dir).map_err(|e| ShmError::Share {
                path: dir.clone(),
                detail: format!("cannot open directory: {e}"),
            })?;
            let st = rustix::fs::fstat(&fd).map_err(|e| ShmError::Share {
                path: dir.clone(),
                detail: format!("cannot stat directory: {e}"),
            })?;
            if Uid::from_raw(st.st_uid) == rustix::process::geteuid() {
                self.fix(&fd, &dir, false)?;
            } else if st.st_gid != self.gid || st.st_mode & 0o070 != 0o070 {
                return Err(ShmError::Share {
                    path: dir,
                    detail: format!(
                        "the directory belongs to uid {} group {} with mode {:04o}, so members of group {} cannot create files in it (the process that created it does not share with the group; recreate it with mode 2770 for that group, e.g. by wifiloc.tmpfiles)",
                        st.st_uid,
                        st.st_gid,
                        st.st_mode & 0o7777,
                        self.gid
                    ),
                });
            }
        }
        Ok(())
    }

    /// Gives every file we own whose name carries one of `ids` (node, port or service ids,
    /// as iceoryx2 writes them into file names) to the group. Returns how many were changed.
    pub fn share(&self, ids: &[String]) -> Result<usize, ShmError> {
        let scans = [
            ScanDir {
                path: self.root.clone(),
                name_prefix: None,
                depth: 3,
            },
            ScanDir {
                path: PathBuf::from(SHM_DIR),
                name_prefix: Some(self.prefix.clone()),
                depth: 1,
            },
        ];
        let mut changed = 0;
        for scan in &scans {
            changed += self.share_in(
                &scan.path,
                scan.name_prefix.as_deref(),
                scan.depth,
                ids,
                false,
                true,
            )?;
        }
        Ok(changed)
    }

    fn share_in(
        &self,
        dir: &Path,
        name_prefix: Option<&str>,
        depth: u32,
        ids: &[String],
        inherited: bool,
        top: bool,
    ) -> Result<usize, ShmError> {
        let Ok(dirfd) = rustix::fs::open(
            dir,
            OFlags::RDONLY | OFlags::DIRECTORY | OFlags::NOFOLLOW | OFlags::CLOEXEC,
            Mode::empty(),
        ) else {
            // not there (yet) or not ours to read: nothing of ours inside
            return Ok(0);
        };
        let Ok(entries) = std::fs::read_dir(dir) else {
            return Ok(0);
        };
        let me = rustix::process::geteuid();
        let mut changed = 0;
        for entry in entries.flatten() {
            let name = entry.file_name();
            let Some(name) = name.to_str() else { continue };
            if name_prefix.is_some_and(|p| !name.starts_with(p)) {
                continue;
            }
            let ours = inherited || has_id(name, ids);
            let Ok(fd) = open_path(&dirfd, Path::new(name)) else {
                continue; // vanished meanwhile
            };
            let Ok(st) = rustix::fs::fstat(&fd) else {
                continue;
            };
            let ft = FileType::from_raw_mode(st.st_mode);
            let path = dir.join(name);
            if ours && Uid::from_raw(st.st_uid) == me {
                let read_only = name.ends_with(&self.data_suffix);
                if self.fix(&fd, &path, read_only)? {
                    changed += 1;
                }
            }
            // Below the root only our own node directory matters; the registry directories
            // (`nodes`, `services`) directly under the root are searched whoever owns them.
            if ft == FileType::Directory && depth > 1 && (ours || !inherited && top) {
                changed += self.share_in(&path, None, depth - 1, ids, ours, false)?;
            }
        }
        drop(dirfd);
        Ok(changed)
    }

    /// Sets group and group bits on the object behind the `O_PATH` descriptor `fd`; true if
    /// anything changed.
    fn fix(&self, fd: &OwnedFd, path: &Path, group_read_only: bool) -> Result<bool, ShmError> {
        let err = |what: &str, e: rustix::io::Errno| ShmError::Share {
            path: path.to_owned(),
            detail: format!("{what}: {e}"),
        };
        let st = rustix::fs::fstat(fd).map_err(|e| err("cannot stat", e))?;
        let ft = FileType::from_raw_mode(st.st_mode);
        if !matches!(
            ft,
            FileType::RegularFile | FileType::Directory | FileType::Socket
        ) {
            return Ok(false);
        }
        let mode = st.st_mode & 0o7777;
        let owner = (mode >> 6) & 0o7;
        let mut group = if ft == FileType::Directory {
            owner
        } else {
            owner & 0o6
        };
        if group_read_only {
            group &= 0o4;
        }
        let mut want = (mode & !0o070) | (group << 3);
        if ft == FileType::Directory {
            want |= Mode::SGID.bits();
        }
        let mut changed = false;
        if st.st_gid != self.gid {
            rustix::fs::chownat(
                fd,
                "",
                None,
                Some(Gid::from_raw(self.gid)),
                AtFlags::EMPTY_PATH,
            )
            .map_err(|e| err(&format!("cannot give to group {}", self.gid), e))?;
            changed = true;
        }
        // chown may clear setgid; compare with the pre-chown mode and always re-apply then
        if changed || want != mode {
            // fchmod does not work on O_PATH descriptors; /proc/self/fd names the same inode
            let proc_path = format!("/proc/self/fd/{}", std::os::fd::AsRawFd::as_raw_fd(fd));
            rustix::fs::chmod(proc_path.as_str(), Mode::from_raw_mode(want))
                .map_err(|e| err(&format!("cannot set mode {want:o}"), e))?;
            changed = true;
        }
        Ok(changed)
    }
}

/// `O_PATH | O_NOFOLLOW`: a handle on the entry itself (never a symlink's target) that works
/// for sockets too; fstat/fchown/chmod via /proc then act on exactly the inode we checked.
fn open_path<Fd: AsFd>(dirfd: Fd, name: &Path) -> rustix::io::Result<OwnedFd> {
    rustix::fs::openat(
        dirfd,
        name,
        OFlags::PATH | OFlags::NOFOLLOW | OFlags::CLOEXEC,
        Mode::empty(),
    )
}

/// True if one of `ids` is a whole `_`/`.`-separated token of `name`.
fn has_id(name: &str, ids: &[String]) -> bool {
    name.split(['_', '.'])
        .any(|tok| !tok.is_empty() && ids.iter().any(|id| id == tok))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_match_whole_tokens_only() {
        let ids = vec!["123".to_owned(), "abc".to_owned()];
        assert!(has_id("iox2_x-y_123.data", &ids));
        assert!(has_id("iox2_abc.service", &ids));
        assert!(has_id("77_123.connection", &ids));
        assert!(!has_id("iox2_1234.data", &ids));
        assert!(!has_id("iox2_0123.data", &ids));
        assert!(!has_id("abcd.service", &ids));
    }

    #[test]
    fn parse_sharing() {
        assert_eq!(GroupSharing::parse("off").ok(), Some(GroupSharing::Off));
        assert_eq!(GroupSharing::parse("auto").ok(), Some(GroupSharing::Auto));
        assert_eq!(
            GroupSharing::parse("4242").ok(),
            Some(GroupSharing::Group(4242))
        );
        match GroupSharing::parse("no-such-group-wifiloc-test") {
            Err(e @ ShmError::NoSuchGroup { .. }) => {
                assert!(e.to_string().contains("no-such-group-wifiloc-test"))
            }
            other => panic!("expected NoSuchGroup, got {other:?}"),
        }
    }
}
