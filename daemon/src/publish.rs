//! Publishing over iceoryx2 with the `shm-protocol` crate's agreed service settings, and the
//! start-up cleanup that makes a restart after `kill -9` work.

use iceoryx2::prelude::{CallbackProgression, NodeState, SignalHandlingMode, ipc};
use shm_protocol::{PoseFix, PosePublisher, create_node};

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
    /// Cleans up after dead processes, then creates a node (iceoryx2's own signal handling
    /// off: the daemon handles signals) and the publisher on `service`.
    pub fn open(service: &str) -> Result<IceoryxSink, String> {
        remove_stale_resources();
        let node = create_node("wifiloc-daemon", SignalHandlingMode::Disabled)
            .map_err(|e| e.to_string())?;
        let publisher = PosePublisher::new(&node, service).map_err(|e| e.to_string())?;
        tracing::info!(service, "publishing fixes over iceoryx2");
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
