//! Publishing over iceoryx2 with the `shm-protocol` crate's agreed service settings, and the
//! start-up cleanup that makes a restart after `kill -9` work.

use iceoryx2::prelude::{CallbackProgression, NodeState, SignalHandlingMode, ipc};
use shm_protocol::{GroupSharing, PoseFix, PosePublisher, create_node_with};

/// Environment variable naming the group that may subscribe (`wifiloc`, a gid, `auto` or
/// `off`); until the config file has an `shm_group` key this is how the unit sets it.
pub const SHM_GROUP_ENV: &str = "WIFILOC_SHM_GROUP";

/// The daemon's group policy: `$WIFILOC_SHM_GROUP` if set, else [`GroupSharing::Auto`]
/// (share with the group of a setgid iceoryx2 root directory, as `wifiloc.tmpfiles` creates).
pub fn sharing_from_env() -> Result<GroupSharing, String> {
    match std::env::var(SHM_GROUP_ENV) {
        Ok(v) => GroupSharing::parse(&v).map_err(|e| format!("{SHM_GROUP_ENV}={v:?}: {e}")),
        Err(std::env::VarError::NotPresent) => Ok(GroupSharing::Auto),
        Err(e) => Err(format!("{SHM_GROUP_ENV}: {e}")),
    }
}

use crate::daemon::FixSink;

/// Removes the shared-memory resources of iceoryx2 nodes whose process died (a daemon killed
/// with SIGKILL leaves its publisher registered, which would block the next start since the
/// pose service allows one publisher). Returns how many dead nodes were cleaned.
pub fn remove_stale_resources() -> usize {
    let mut cleaned = 0;
    let r = iceoryx2::node::Node::<ipc::Service>::list(
        iceoryx2::config::Config::global_config(),
        |state| {
            if let NodeState::<ipc::Service>::Dead(view) = state {
                match view.try_remove_stale_resources() {
                    Ok(()) => cleaned += 1,
                    Err(e) => tracing::warn!(
                        "cannot remove stale iceoryx2 resources of a dead node: {e:?}"
                    ),
                }
            }
            CallbackProgression::Continue
        },
    );
    if let Err(e) = r {
        tracing::warn!("cannot list iceoryx2 nodes to clean up dead ones: {e:?}");
    }
    if cleaned > 0 {
        tracing::info!(
            nodes = cleaned,
            "removed stale iceoryx2 resources of dead processes"
        );
    }
    cleaned
}

/// The daemon's iceoryx2 publisher (node + pose and event services).
pub struct IceoryxSink {
    // Field order = drop order: ports before the node that owns them.
    publisher: PosePublisher,
    _node: iceoryx2::node::Node<ipc::Service>,
}

impl std::fmt::Debug for IceoryxSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IceoryxSink")
            .field("service", &self.publisher.service_name())
            .finish_non_exhaustive()
    }
}

impl IceoryxSink {
    /// [`IceoryxSink::open_with`] with the group policy from [`sharing_from_env`].
    pub fn open(service: &str) -> Result<IceoryxSink, String> {
        IceoryxSink::open_with(service, sharing_from_env()?)
    }

    /// Cleans up after dead processes, then creates a node (iceoryx2's own signal handling
    /// off: the daemon handles signals) and the publisher on `service`, sharing its files with
    /// the group `sharing` resolves to so subscribers of other users in it can connect.
    pub fn open_with(service: &str, sharing: GroupSharing) -> Result<IceoryxSink, String> {
        remove_stale_resources();
        let node = create_node_with(
            "wifiloc-daemon",
            SignalHandlingMode::Disabled,
            iceoryx2::config::Config::global_config(),
            sharing,
        )
        .map_err(|e| e.to_string())?;
        let publisher =
            PosePublisher::with_sharing(&node, service, sharing).map_err(|e| e.to_string())?;
        match publisher.shared_gid() {
            Some(gid) => tracing::info!(
                service,
                gid,
                "publishing fixes over iceoryx2; subscribers in group {gid} may connect"
            ),
            None => tracing::info!(
                service,
                "publishing fixes over iceoryx2 (owner-only: subscribers must run as this user)"
            ),
        }
        Ok(IceoryxSink {
            publisher,
            _node: node,
        })
    }
}

impl FixSink for IceoryxSink {
    fn publish(&mut self, msg: &PoseFix) -> Result<(), String> {
        self.publisher
            .publish(msg)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }

    fn maintain(&mut self) {
        if let Err(e) = self.publisher.maintain() {
            tracing::debug!("iceoryx2 maintenance failed: {e}");
        }
    }
}
