//! Service names, QoS and the open/create helpers that make the daemon and every subscriber
//! agree on one service configuration.
//!
//! Two iceoryx2 services carry a pose stream named `N` (default [`POSE_SERVICE_NAME`]):
//! * publish-subscribe `N` with payload [`PoseFix`] (history [`HISTORY_SIZE`], so a late
//!   subscriber gets the last fix like a latched topic);
//! * event `N/event` ([`event_service_name`]) on which the publisher signals
//!   [`EVENT_NEW_FIX`] after every send, so subscribers block instead of polling.
//!
//! Only the daemon creates the services ([`PosePublisher`], `open_or_create`); subscribers
//! open them and, before the daemon is up, wait ([`PoseSubscriber::wait_for_daemon`]). So
//! service files are always the daemon's, handed to the group once, never half-shared by a
//! subscriber of another user. Both sides repair connections that failed while a peer's fresh
//! files were not yet shared (see `heal`).

use std::cell::{Cell, RefCell};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::{DegradationAction, DegradationCause, DegradationInfo};

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::ReceiveError;
use iceoryx2::port::SendError;
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::update_connections::{ConnectionFailure, UpdateConnections};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::event::PortFactory as EventPortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubPortFactory;
use iceoryx2::service::service_name::ServiceNameError;
use iceoryx2::waitset::{
    WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError, WaitSetRunResult,
};

use crate::access::{GroupShare, GroupSharing};
use crate::pose::PoseFix;

/// Longest a subscriber sleeps without re-checking for samples (see `PoseSubscriber::wait`).
const RECHECK_INTERVAL: Duration = Duration::from_millis(250);
/// How often a subscriber looks again for the daemon's services.
pub const OPEN_RETRY: Duration = Duration::from_millis(150);
/// How long "permission denied" on opening the daemon's services counts as the daemon still
/// handing its fresh files to the group (it does so microseconds after creating them, much
/// later under CPU load) before it is reported.
pub const PERMISSION_GRACE: Duration = Duration::from_secs(2);
/// Wait after a failed connection before repairing it, so the peer has shared its files.
const HEAL_DELAY: Duration = Duration::from_millis(200);
/// A subscriber re-registers at most this often.
const RESUBSCRIBE_MIN_INTERVAL: Duration = Duration::from_millis(500);
/// A publisher re-registers at most this often; the interval doubles while failures go on
/// (up to [`HEAL_BACKOFF_MAX`]), so a peer that keeps failing cannot make it churn.
const REPUBLISH_MIN_INTERVAL: Duration = Duration::from_secs(1);
/// Longest interval between two repairs of the same kind.
const HEAL_BACKOFF_MAX: Duration = Duration::from_secs(30);
/// A publisher is there but no fix arrived for this long: the data path is assumed broken
/// and the subscriber re-registers (the daemon publishes about once a second; a needless
/// re-registration costs only the repeat of the last fix, which is dropped).
/// Doubles after each such re-registration that brought nothing (up to [`HEAL_BACKOFF_MAX`]).
const STALL_TIMEOUT: Duration = Duration::from_secs(3);
/// Files are also re-shared this often, in case a connection appeared between two checks.
const SHARE_REFRESH: Duration = Duration::from_secs(1);
/// Default pose service; the daemon's `--service` and `wifiloc watch --service` override it.
pub const POSE_SERVICE_NAME: &str = "wifiloc/pose";

/// Suffix appended to the pose service name to form its event service.
pub const EVENT_SERVICE_SUFFIX: &str = "/event";

/// Event service of the default pose service (`wifiloc/pose/event`).
pub const POSE_EVENT_SERVICE_NAME: &str = "wifiloc/pose/event";

/// Fixes kept for late subscribers: 1 = the last fix, delivered on connect (latched topic).
pub const HISTORY_SIZE: usize = 1;

/// Largest receive queue a subscriber may ask for; also the service's capacity per subscriber.
pub const SUBSCRIBER_MAX_BUFFER_SIZE: usize = 16;

/// Queue length the helper subscriber uses; at one fix per second a subscriber may stall 8 s
/// before the oldest fix is overwritten (safe overflow: the publisher never blocks).
pub const SUBSCRIBER_BUFFER_SIZE: usize = 8;

/// Samples a subscriber may hold at once; the helper copies out, so 2 is plenty.
pub const SUBSCRIBER_MAX_BORROWED_SAMPLES: usize = 2;

/// Exactly one daemon publishes; a second daemon on the same service fails to start.
pub const MAX_PUBLISHERS: usize = 1;

/// Concurrent subscriber ports supported.
pub const MAX_SUBSCRIBERS: usize = 16;

/// Nodes (processes) that may have the services open: subscribers + daemon + tools.
pub const MAX_NODES: usize = 24;

/// Event notifiers: only the daemon.
pub const MAX_NOTIFIERS: usize = 1;

/// Event listeners: one per subscriber.
pub const MAX_LISTENERS: usize = 16;

/// Event id sent after every published fix.
pub const EVENT_NEW_FIX: usize = 1;

/// Event id emitted when the publisher's notifier appears (daemon started).
pub const EVENT_PUBLISHER_STARTED: usize = 2;

/// Event id emitted when the publisher's notifier is dropped (clean daemon shutdown).
pub const EVENT_PUBLISHER_STOPPED: usize = 3;

/// Event id emitted when a dead publisher (crashed daemon) is cleaned up.
pub const EVENT_PUBLISHER_DEAD: usize = 4;

/// Highest event id used, part of the event service QoS.
pub const EVENT_ID_MAX: usize = 4;

// The QoS values must be mutually consistent; checked at compile time.
const _: () = {
    assert!(HISTORY_SIZE >= 1);
    assert!(HISTORY_SIZE <= SUBSCRIBER_BUFFER_SIZE);
    assert!(SUBSCRIBER_BUFFER_SIZE <= SUBSCRIBER_MAX_BUFFER_SIZE);
    assert!(MAX_NODES >= MAX_SUBSCRIBERS + MAX_PUBLISHERS);
    assert!(MAX_LISTENERS >= MAX_SUBSCRIBERS);
    assert!(EVENT_NEW_FIX <= EVENT_ID_MAX);
    assert!(EVENT_PUBLISHER_STARTED <= EVENT_ID_MAX);
    assert!(EVENT_PUBLISHER_STOPPED <= EVENT_ID_MAX);
    assert!(EVENT_PUBLISHER_DEAD <= EVENT_ID_MAX);
};

/// The pose publish-subscribe service handle.
pub type PoseService = PubSubPortFactory<ipc::Service, PoseFix, ()>;

/// The pose event service handle.
pub type PoseEventService = EventPortFactory<ipc::Service>;

/// Everything that can go wrong talking to iceoryx2, with the service name for context.
#[derive(Debug, thiserror::Error)]
pub enum ShmError {
    /// The node (this process's iceoryx2 identity) could not be created.
    #[error(
        "cannot create iceoryx2 node {name:?}: {source} (is /tmp/iceoryx2 or /dev/shm writable?)"
    )]
    Node {
        /// Node name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: NodeCreationFailure,
    },
    /// The node name is not acceptable to iceoryx2.
    #[error("invalid iceoryx2 node name {name:?}: {source:?}")]
    NodeName {
        /// The rejected name.
        name: String,
        /// iceoryx2's reason.
        source: SemanticStringError,
    },
    /// The service name is not acceptable to iceoryx2.
    #[error("invalid iceoryx2 service name {name:?}: {source}")]
    ServiceName {
        /// The rejected name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: ServiceNameError,
    },
    /// The pose service exists with a different type or incompatible QoS (other wifiloc version?).
    #[error("cannot open or create pose service {name:?}: {source} ({hint})", hint = open_hint(&format!("{source:?}")))]
    PoseService {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The event service exists with incompatible settings.
    #[error("cannot open or create event service {name:?}: {source} ({hint})", hint = open_hint(&format!("{source:?}")))]
    EventService {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: EventOpenOrCreateError,
    },
    /// The publisher port could not be created; `ExceedsMaxSupportedPublishers` means another
    /// daemon already publishes on this service.
    #[error(
        "cannot create publisher on {name:?}: {source} (ExceedsMaxSupportedPublishers means another wifiloc daemon already publishes on this service)"
    )]
    Publisher {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: PublisherCreateError,
    },
    /// The subscriber port could not be created (too many subscribers?).
    #[error("cannot create subscriber on {name:?}: {source}")]
    Subscriber {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: SubscriberCreateError,
    },
    /// The notifier port could not be created.
    #[error("cannot create event notifier on {name:?}: {source}")]
    Notifier {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: NotifierCreateError,
    },
    /// The listener port could not be created (too many listeners?).
    #[error("cannot create event listener on {name:?}: {source}")]
    Listener {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: ListenerCreateError,
    },
    /// Sending a fix failed.
    #[error("cannot publish fix on {name:?}: {source}")]
    Send {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: SendError,
    },
    /// Signalling the event failed.
    #[error("cannot notify subscribers on {name:?}: {source}")]
    Notify {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: NotifierNotifyError,
    },
    /// Updating the publisher's subscriber connections failed.
    #[error("cannot update subscriber connections on {name:?}: {source}")]
    Connections {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: ConnectionFailure,
    },
    /// Receiving a fix failed.
    #[error("cannot receive fix on {name:?}: {source}")]
    Receive {
        /// Service name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: ReceiveError,
    },
    /// Waiting for the event failed.
    #[error("cannot wait for fixes on {name:?}: {detail}")]
    Wait {
        /// Service name.
        name: String,
        /// What failed.
        detail: String,
    },
    /// The configured shared-memory group does not exist.
    #[error("shared-memory group {name:?} does not exist (create it, e.g. with wifiloc.sysusers)")]
    NoSuchGroup {
        /// The name asked for.
        name: String,
    },
    /// We cannot hand our files to a group we are not in.
    #[error(
        "this process (uid {uid}) is not a member of shared-memory group {gid}, so it cannot give its iceoryx2 files to that group (add it with `usermod -aG`, or run with Group=/SupplementaryGroups=)",
        uid = rustix::process::geteuid().as_raw()
    )]
    NotMember {
        /// The group.
        gid: u32,
    },
    /// This user may not use the iceoryx2 root directory (not in the daemon's group).
    #[error(
        "permission denied on the iceoryx2 directory {path:?} (owner uid {owner}, group {gid}, mode {mode:04o}): this user (uid {uid}) is not allowed to subscribe; add it to group {gid} (`usermod -aG <group> <user>`, then log in again)",
        uid = rustix::process::geteuid().as_raw()
    )]
    RootAccess {
        /// The root directory.
        path: std::path::PathBuf,
        /// Its owner.
        owner: u32,
        /// Its group: the one to join.
        gid: u32,
        /// Its mode bits.
        mode: u32,
    },
    /// The daemon has not created the pose service (yet).
    #[error(
        "no daemon has created pose service {name:?} (is wifiloc running, with this --service?)"
    )]
    NotPublished {
        /// Service name.
        name: String,
    },
    /// Handing one of our iceoryx2 files to the group failed.
    #[error("cannot share iceoryx2 file {path:?} with the group: {detail}")]
    Share {
        /// The file.
        path: std::path::PathBuf,
        /// What failed.
        detail: String,
    },
}

/// What an operator should try when opening a service failed with iceoryx2 reason `reason`.
fn open_hint(reason: &str) -> &'static str {
    if reason.contains("InsufficientPermissions") {
        "the service belongs to another user who does not share it with a group of ours: the daemon needs shm_group and this user must be in that group"
    } else {
        "an existing service with a different PoseFix version or QoS? remove stale ones with `iox2 service` or restart the daemon"
    }
}

/// Name of the event service that belongs to pose service `pose_service`.
pub fn event_service_name(pose_service: &str) -> String {
    format!("{pose_service}{EVENT_SERVICE_SUFFIX}")
}

fn service_name(name: &str) -> Result<ServiceName, ShmError> {
    ServiceName::new(name).map_err(|source| ShmError::ServiceName {
        name: name.to_owned(),
        source,
    })
}

/// Creates this process's iceoryx2 node; `signals` decides whether iceoryx2 installs its own
/// SIGINT/SIGTERM handler (tools: yes; a daemon with its own signal handling: `Disabled`).
/// Uses iceoryx2's global config and [`GroupSharing::Auto`].
pub fn create_node(
    name: &str,
    signals: SignalHandlingMode,
) -> Result<Node<ipc::Service>, ShmError> {
    create_node_with(
        name,
        signals,
        iceoryx2::config::Config::global_config(),
        GroupSharing::Auto,
    )
}

/// [`create_node`] with an explicit iceoryx2 config (root path, prefix) and group policy: with
/// a group, the registry directories are made group-writable (when ours) and the node's own
/// files are handed to the group, so a peer of another user in that group can see it alive.
pub fn create_node_with(
    name: &str,
    signals: SignalHandlingMode,
    config: &iceoryx2::config::Config,
    sharing: GroupSharing,
) -> Result<Node<ipc::Service>, ShmError> {
    let node_name = NodeName::new(name).map_err(|source| ShmError::NodeName {
        name: name.to_owned(),
        source,
    })?;
    let share = sharing
        .resolve(config)?
        .map(|gid| GroupShare::new(config, gid));
    if let Some(share) = &share {
        share.prepare_dirs(config)?;
    }
    crate::access::check_root_access(config)?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(signals)
        .create::<ipc::Service>()
        .map_err(|source| ShmError::Node {
            name: name.to_owned(),
            source,
        })?;
    if let Some(share) = &share {
        share.share(&[node.id().value().to_string()])?;
        tracing::debug!(gid = share.gid(), "iceoryx2 node files shared with group");
    }
    Ok(node)
}

/// Ids (as iceoryx2 writes them into file names) of a node's services.
fn service_ids(
    node: &Node<ipc::Service>,
    pose: &PoseService,
    event: &PoseEventService,
) -> Vec<String> {
    vec![
        node.id().value().to_string(),
        pose.service_hash().as_str().to_owned(),
        pose.unique_service_id().value().to_string(),
        event.service_hash().as_str().to_owned(),
        event.unique_service_id().value().to_string(),
    ]
}

/// The group sharer for a port on `node`, if `sharing` resolves to a group.
fn port_share(
    node: &Node<ipc::Service>,
    sharing: GroupSharing,
) -> Result<Option<GroupShare>, ShmError> {
    Ok(sharing
        .resolve(node.config())?
        .map(|gid| GroupShare::new(node.config(), gid)))
}

/// Runs `share` over `ids` if there is a sharer.
fn share_files(share: &Option<GroupShare>, ids: &[String]) -> Result<(), ShmError> {
    if let Some(share) = share {
        let n = share.share(ids)?;
        tracing::trace!(
            files = n,
            gid = share.gid(),
            "iceoryx2 files shared with group"
        );
    }
    Ok(())
}

/// Opens (or creates) the pose publish-subscribe service with the one agreed QoS: the
/// daemon's side (subscribers only open, see [`PoseSubscriber::wait_for_daemon`]); never a
/// hand-rolled builder, or opening fails on a QoS mismatch.
pub fn open_pose_service(
    node: &Node<ipc::Service>,
    pose_service: &str,
) -> Result<PoseService, ShmError> {
    node.service_builder(&service_name(pose_service)?)
        .publish_subscribe::<PoseFix>()
        .history_size(HISTORY_SIZE)
        .subscriber_max_buffer_size(SUBSCRIBER_MAX_BUFFER_SIZE)
        .subscriber_max_borrowed_samples(SUBSCRIBER_MAX_BORROWED_SAMPLES)
        .enable_safe_overflow(true)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|source| ShmError::PoseService {
            name: pose_service.to_owned(),
            source,
        })
}

/// Opens (or creates) the event service that belongs to `pose_service`, with the agreed QoS.
pub fn open_pose_event_service(
    node: &Node<ipc::Service>,
    pose_service: &str,
) -> Result<PoseEventService, ShmError> {
    let name = event_service_name(pose_service);
    node.service_builder(&service_name(&name)?)
        .event()
        .max_notifiers(MAX_NOTIFIERS)
        .max_listeners(MAX_LISTENERS)
        .max_nodes(MAX_NODES)
        .event_id_max_value(EVENT_ID_MAX)
        .notifier_created_event(EventId::new(EVENT_PUBLISHER_STARTED))
        .notifier_dropped_event(EventId::new(EVENT_PUBLISHER_STOPPED))
        .notifier_dead_event(EventId::new(EVENT_PUBLISHER_DEAD))
        .open_or_create()
        .map_err(|source| ShmError::EventService { name, source })
}

/// How one open-only attempt of both services went.
enum OpenAttempt {
    /// Both services are there and readable.
    Open(PoseService, PoseEventService),
    /// The daemon has not created (or is just creating / removing) one of them.
    Missing,
    /// A file of the services is not readable (yet): the creator may still be handing it to
    /// the group; the error to report if that lasts.
    Denied(ShmError),
}

/// Opens both services without creating them: only the daemon creates, so a subscriber never
/// owns (and never half-shares) the service files another user has to read.
fn try_open_existing(
    node: &Node<ipc::Service>,
    pose_service: &str,
) -> Result<OpenAttempt, ShmError> {
    use iceoryx2::service::builder::event::EventOpenError as EOE;
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as POE;
    let pose = node
        .service_builder(&service_name(pose_service)?)
        .publish_subscribe::<PoseFix>()
        .history_size(HISTORY_SIZE)
        .subscriber_max_buffer_size(SUBSCRIBER_MAX_BUFFER_SIZE)
        .subscriber_max_borrowed_samples(SUBSCRIBER_MAX_BORROWED_SAMPLES)
        .enable_safe_overflow(true)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open();
    let pose = match pose {
        Ok(p) => p,
        Err(POE::DoesNotExist | POE::HangsInCreation | POE::IsMarkedForDestruction) => {
            return Ok(OpenAttempt::Missing);
        }
        Err(e) => {
            let err = ShmError::PoseService {
                name: pose_service.to_owned(),
                source: PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(e),
            };
            return match e {
                POE::InsufficientPermissions => Ok(OpenAttempt::Denied(err)),
                _ => Err(err),
            };
        }
    };
    let name = event_service_name(pose_service);
    let event = node
        .service_builder(&service_name(&name)?)
        .event()
        .max_notifiers(MAX_NOTIFIERS)
        .max_listeners(MAX_LISTENERS)
        .max_nodes(MAX_NODES)
        .event_id_max_value(EVENT_ID_MAX)
        .notifier_created_event(EventId::new(EVENT_PUBLISHER_STARTED))
        .notifier_dropped_event(EventId::new(EVENT_PUBLISHER_STOPPED))
        .notifier_dead_event(EventId::new(EVENT_PUBLISHER_DEAD))
        .open();
    match event {
        Ok(ev) => Ok(OpenAttempt::Open(pose, ev)),
        Err(EOE::DoesNotExist | EOE::HangsInCreation) => Ok(OpenAttempt::Missing),
        Err(e) => {
            let err = ShmError::EventService {
                name,
                source: EventOpenOrCreateError::EventOpenError(e),
            };
            match e {
                EOE::InsufficientPermissions => Ok(OpenAttempt::Denied(err)),
                _ => Err(err),
            }
        }
    }
}

/// The daemon's end: publishes fixes and wakes subscribers; the one place that knows that a
/// send must be followed by a notify.
pub struct PosePublisher {
    name: String,
    service: PoseService,
    _event: PoseEventService,
    // `None` only between dropping a degraded port and creating its replacement
    publisher: Option<Publisher<ipc::Service, PoseFix, ()>>,
    notifier: Notifier<ipc::Service>,
    known_subscribers: usize,
    share: Option<GroupShare>,
    ids: Vec<String>,
    /// Set by iceoryx2 when a connection to a subscriber could not be established.
    degraded: Arc<AtomicBool>,
    degraded_since: Option<Instant>,
    last_recreate: Instant,
    republish_interval: Duration,
    /// Where in `ids` the publisher port's id is (replaced when the port is).
    publisher_id_index: usize,
    last_share: Instant,
    last_fix: Option<PoseFix>,
}

impl std::fmt::Debug for PosePublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PosePublisher")
            .field("service", &self.name)
            .field("known_subscribers", &self.known_subscribers)
            .finish_non_exhaustive()
    }
}

/// A degradation handler that records the failure in `flag` (we heal it ourselves).
fn flag_degradation(
    flag: &Arc<AtomicBool>,
) -> impl Fn(DegradationCause, &DegradationInfo) -> DegradationAction + Send + 'static {
    let flag = Arc::clone(flag);
    move |_cause, _info| {
        flag.store(true, Ordering::Relaxed);
        DegradationAction::Ignore
    }
}

fn create_publisher(
    service: &PoseService,
    name: &str,
    degraded: &Arc<AtomicBool>,
) -> Result<Publisher<ipc::Service, PoseFix, ()>, ShmError> {
    service
        .publisher_builder()
        .set_degradation_handler(flag_degradation(degraded))
        .create()
        .map_err(|source| ShmError::Publisher {
            name: name.to_owned(),
            source,
        })
}

impl PosePublisher {
    /// Opens both services and creates the publisher and notifier ports
    /// ([`GroupSharing::Auto`]).
    pub fn new(node: &Node<ipc::Service>, pose_service: &str) -> Result<PosePublisher, ShmError> {
        PosePublisher::with_sharing(node, pose_service, GroupSharing::Auto)
    }

    /// [`PosePublisher::new`] with an explicit group policy; with a group, every file of these
    /// services and ports that we create is handed to it right after creation (data segment
    /// group read-only), and again whenever subscribers come or go (new connections).
    pub fn with_sharing(
        node: &Node<ipc::Service>,
        pose_service: &str,
        sharing: GroupSharing,
    ) -> Result<PosePublisher, ShmError> {
        let name = pose_service.to_owned();
        let share = port_share(node, sharing)?;
        let service = open_pose_service(node, pose_service)?;
        let event = open_pose_event_service(node, pose_service)?;
        let mut ids = service_ids(node, &service, &event);
        share_files(&share, &ids)?;
        let degraded = Arc::new(AtomicBool::new(false));
        let publisher = create_publisher(&service, &name, &degraded)?;
        let publisher_id_index = ids.len();
        ids.push(publisher.id().value().to_string());
        // before the notifier: its "publisher started" event is what wakes waiting subscribers
        share_files(&share, &ids)?;
        let notifier = event
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_NEW_FIX))
            .create()
            .map_err(|source| ShmError::Notifier {
                name: event_service_name(&name),
                source,
            })?;
        ids.push(notifier.id().value().to_string());
        share_files(&share, &ids)?;
        let known_subscribers = service.dynamic_config().number_of_subscribers();
        tracing::debug!(service = %name, group = ?share.as_ref().map(GroupShare::gid), "pose publisher ready");
        let now = Instant::now();
        Ok(PosePublisher {
            name,
            service,
            _event: event,
            publisher: Some(publisher),
            notifier,
            known_subscribers,
            share,
            ids,
            degraded,
            degraded_since: None,
            last_recreate: now,
            republish_interval: REPUBLISH_MIN_INTERVAL,
            publisher_id_index,
            last_share: now,
            last_fix: None,
        })
    }

    /// The group our files are shared with (`None`: owner-only).
    pub fn shared_gid(&self) -> Option<u32> {
        self.share.as_ref().map(GroupShare::gid)
    }

    /// The pose service name this publisher sends on.
    pub fn service_name(&self) -> &str {
        &self.name
    }

    /// Sends one fix (copying 264 bytes) and wakes all listeners; never blocks on a slow
    /// subscriber (safe overflow drops that subscriber's oldest fix). Returns the number of
    /// subscribers the fix was delivered to.
    pub fn publish(&mut self, fix: &PoseFix) -> Result<usize, ShmError> {
        self.heal()?;
        // read before the send: a subscriber that registers during the send is shared next time
        let before = self.service.dynamic_config().number_of_subscribers();
        let delivered = self.send(fix)?;
        self.last_fix = Some(*fix);
        self.share_if_changed(before)?;
        self.notify()?;
        Ok(delivered)
    }

    fn send(&self, fix: &PoseFix) -> Result<usize, ShmError> {
        let Some(publisher) = &self.publisher else {
            return Ok(0);
        };
        publisher.send_copy(*fix).map_err(|source| ShmError::Send {
            name: self.name.clone(),
            source,
        })
    }

    /// After a send or connection update that saw `before` subscribers: shares the
    /// connections we created when the subscriber set changed (or at the periodic refresh).
    fn share_if_changed(&mut self, before: usize) -> Result<(), ShmError> {
        if before != self.known_subscribers || self.last_share.elapsed() >= SHARE_REFRESH {
            share_files(&self.share, &self.ids)?;
            self.last_share = Instant::now();
        }
        self.known_subscribers = before;
        Ok(())
    }

    /// A connection to a subscriber failed (typically: its files were not yet shared with the
    /// group when we tried). iceoryx2 retries only when the subscriber list changes, so after
    /// a short delay we replace our publisher port: every subscriber reconnects to the new one
    /// and gets the last fix again (history; subscribers drop the repeat).
    fn heal(&mut self) -> Result<(), ShmError> {
        if self.degraded.swap(false, Ordering::Relaxed) {
            self.degraded_since.get_or_insert_with(Instant::now);
        }
        let due = match self.degraded_since {
            None => self.publisher.is_none(),
            Some(t) => {
                t.elapsed() >= HEAL_DELAY && self.last_recreate.elapsed() >= self.republish_interval
            }
        };
        if !due {
            return Ok(());
        }
        tracing::debug!(service = %self.name, "a subscriber connection failed; recreating the publisher port");
        self.degraded_since = None;
        // back off while failures follow each other; start over after a quiet minute
        self.republish_interval = if self.last_recreate.elapsed() >= 2 * HEAL_BACKOFF_MAX {
            REPUBLISH_MIN_INTERVAL
        } else {
            (self.republish_interval * 2).min(HEAL_BACKOFF_MAX)
        };
        self.last_recreate = Instant::now();
        self.publisher = None; // one publisher per service: the old one must go first
        let publisher = create_publisher(&self.service, &self.name, &self.degraded)?;
        self.ids[self.publisher_id_index] = publisher.id().value().to_string();
        self.publisher = Some(publisher);
        share_files(&self.share, &self.ids)?;
        self.last_share = Instant::now();
        if let Some(fix) = self.last_fix {
            self.send(&fix)?;
            share_files(&self.share, &self.ids)?;
        }
        self.notify()
    }

    /// Call a few times per second between fixes: hands the last fix (history) to newly
    /// connected subscribers right away and wakes them, instead of leaving them waiting for the
    /// next window, and repairs connections that failed. Returns true if new subscribers were
    /// served.
    pub fn maintain(&mut self) -> Result<bool, ShmError> {
        self.heal()?;
        let before = self.service.dynamic_config().number_of_subscribers();
        if before == self.known_subscribers && self.last_share.elapsed() < SHARE_REFRESH {
            return Ok(false);
        }
        let grew = before > self.known_subscribers;
        if let Some(publisher) = &self.publisher {
            publisher
                .update_connections()
                .map_err(|source| ShmError::Connections {
                    name: self.name.clone(),
                    source,
                })?;
        }
        self.share_if_changed(before)?;
        if grew {
            self.notify()?;
        }
        Ok(grew)
    }

    /// Number of subscriber ports currently connected to the pose service.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    fn notify(&self) -> Result<(), ShmError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|source| ShmError::Notify {
                name: event_service_name(&self.name),
                source,
            })
    }
}

/// What ended a [`PoseSubscriber::wait`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// At least one fix is ready for [`PoseSubscriber::recv`].
    Ready,
    /// The timeout passed without a fix.
    Timeout,
    /// SIGINT or SIGTERM arrived (only with iceoryx2 signal handling enabled on the node).
    Interrupted,
    /// The publisher stopped or died; keep waiting to pick the daemon up again after a restart.
    PublisherGone,
}

/// What [`PoseSubscriber::wait_for_daemon`] ended with.
#[derive(Debug)]
pub enum Connect {
    /// The daemon's services exist and we are subscribed (boxed: the ports are large).
    Connected(Box<PoseSubscriber>),
    /// The timeout passed before the daemon created its services.
    Timeout,
    /// SIGINT or SIGTERM arrived (only with iceoryx2 signal handling enabled on the node).
    Interrupted,
}

/// Self-healing state of a subscriber's data path.
struct Health {
    /// Last time data arrived, we (re)subscribed or a publisher appeared.
    progress: Instant,
    last_resubscribe: Instant,
    last_share: Instant,
    /// Current stall timeout ([`STALL_TIMEOUT`], doubled per fruitless re-registration).
    stall_after: Duration,
    /// The last fix handed out, to drop the repeat a reconnection delivers (history).
    last_fix: Option<PoseFix>,
}

/// A subscriber's end: receives fixes (history first) and blocks on the event service.
pub struct PoseSubscriber {
    name: String,
    service: PoseService,
    _event: PoseEventService,
    // created before `subscriber` so the publisher's wake-up after connecting reaches us
    listener: Listener<ipc::Service>,
    subscriber: RefCell<Subscriber<ipc::Service, PoseFix, ()>>,
    signals: SignalHandlingMode,
    share: Option<GroupShare>,
    ids: RefCell<Vec<String>>,
    known_publishers: Cell<usize>,
    /// Set by iceoryx2 when a connection to a publisher could not be established.
    degraded: Arc<AtomicBool>,
    health: RefCell<Health>,
}

impl std::fmt::Debug for PoseSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PoseSubscriber")
            .field("service", &self.name)
            .finish_non_exhaustive()
    }
}

fn create_subscriber(
    service: &PoseService,
    name: &str,
    degraded: &Arc<AtomicBool>,
) -> Result<Subscriber<ipc::Service, PoseFix, ()>, ShmError> {
    service
        .subscriber_builder()
        .buffer_size(SUBSCRIBER_BUFFER_SIZE)
        .set_degradation_handler(flag_degradation(degraded))
        .create()
        .map_err(|source| ShmError::Subscriber {
            name: name.to_owned(),
            source,
        })
}

impl PoseSubscriber {
    /// Opens the daemon's services and connects ([`GroupSharing::Auto`]: shares with the
    /// daemon's group when the iceoryx2 root directory says so). Fails with
    /// [`ShmError::NotPublished`] if the daemon has not created them; use
    /// [`PoseSubscriber::wait_for_daemon`] to wait for it.
    pub fn new(node: &Node<ipc::Service>, pose_service: &str) -> Result<PoseSubscriber, ShmError> {
        PoseSubscriber::with_sharing(node, pose_service, GroupSharing::Auto)
    }

    /// [`PoseSubscriber::new`] with an explicit group policy. A subscriber of another user
    /// must share too: the daemon writes into our listener's event socket and connection queue,
    /// and checks our node's liveness.
    pub fn with_sharing(
        node: &Node<ipc::Service>,
        pose_service: &str,
        sharing: GroupSharing,
    ) -> Result<PoseSubscriber, ShmError> {
        match PoseSubscriber::wait_for_daemon(node, pose_service, sharing, Some(Duration::ZERO))? {
            Connect::Connected(s) => Ok(*s),
            Connect::Timeout | Connect::Interrupted => Err(ShmError::NotPublished {
                name: pose_service.to_owned(),
            }),
        }
    }

    /// Subscribes once the daemon has created its services, re-checking every
    /// [`OPEN_RETRY`]; subscribers never create them, so they never own files the daemon must
    /// read. "Permission denied" right after the daemon created them is the daemon still
    /// handing them to the group: retried for [`PERMISSION_GRACE`] before it is reported.
    pub fn wait_for_daemon(
        node: &Node<ipc::Service>,
        pose_service: &str,
        sharing: GroupSharing,
        timeout: Option<Duration>,
    ) -> Result<Connect, ShmError> {
        let share = port_share(node, sharing)?;
        let start = Instant::now();
        let mut denied_since: Option<Instant> = None;
        loop {
            match try_open_existing(node, pose_service)? {
                OpenAttempt::Open(service, event) => {
                    return PoseSubscriber::connect(node, pose_service, share, service, event)
                        .map(|s| Connect::Connected(Box::new(s)));
                }
                OpenAttempt::Missing => denied_since = None,
                OpenAttempt::Denied(e) => {
                    let since = *denied_since.get_or_insert_with(Instant::now);
                    if since.elapsed() >= PERMISSION_GRACE {
                        return Err(e);
                    }
                    tracing::debug!(service = pose_service, "service not readable yet; retrying");
                    // the grace period outlasts a zero timeout: a denial is decided, not raced
                    if let Err(_interrupt) = node.wait(OPEN_RETRY) {
                        return Ok(Connect::Interrupted);
                    }
                    continue;
                }
            }
            if timeout.is_some_and(|t| start.elapsed() >= t) {
                return Ok(Connect::Timeout);
            }
            if let Err(_interrupt) = node.wait(OPEN_RETRY) {
                return Ok(Connect::Interrupted);
            }
        }
    }

    fn connect(
        node: &Node<ipc::Service>,
        pose_service: &str,
        share: Option<GroupShare>,
        service: PoseService,
        event: PoseEventService,
    ) -> Result<PoseSubscriber, ShmError> {
        let name = pose_service.to_owned();
        let mut ids = service_ids(node, &service, &event);
        share_files(&share, &ids)?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|source| ShmError::Listener {
                name: event_service_name(&name),
                source,
            })?;
        ids.push(listener.id().value().to_string());
        share_files(&share, &ids)?;
        let degraded = Arc::new(AtomicBool::new(false));
        let subscriber = create_subscriber(&service, &name, &degraded)?;
        ids.push(subscriber.id().value().to_string());
        share_files(&share, &ids)?;
        let known_publishers = service.dynamic_config().number_of_publishers();
        let now = Instant::now();
        Ok(PoseSubscriber {
            name,
            service,
            _event: event,
            listener,
            subscriber: RefCell::new(subscriber),
            signals: node.signal_handling_mode(),
            share,
            ids: RefCell::new(ids),
            known_publishers: Cell::new(known_publishers),
            degraded,
            health: RefCell::new(Health {
                progress: now,
                last_resubscribe: now,
                last_share: now,
                stall_after: STALL_TIMEOUT,
                last_fix: None,
            }),
        })
    }

    /// The group our files are shared with (`None`: owner-only).
    pub fn shared_gid(&self) -> Option<u32> {
        self.share.as_ref().map(GroupShare::gid)
    }

    /// After an iceoryx2 call that may have connected to publishers seen as `before`: shares
    /// the connection files we created when the publisher set changed (or periodically).
    fn share_if_changed(&self, before: usize) -> Result<(), ShmError> {
        let mut h = self.health.borrow_mut();
        if before != self.known_publishers.get() {
            if before > self.known_publishers.get() {
                h.progress = Instant::now();
            }
            self.known_publishers.set(before);
        } else if h.last_share.elapsed() < SHARE_REFRESH {
            return Ok(());
        }
        h.last_share = Instant::now();
        drop(h);
        share_files(&self.share, &self.ids.borrow())
    }

    /// Replaces our subscriber port (a new registration makes both sides retry their
    /// connections), at most every [`RESUBSCRIBE_MIN_INTERVAL`].
    fn resubscribe(&self, why: &str) -> Result<(), ShmError> {
        {
            let mut h = self.health.borrow_mut();
            if h.last_resubscribe.elapsed() < RESUBSCRIBE_MIN_INTERVAL {
                return Ok(());
            }
            let now = Instant::now();
            h.last_resubscribe = now;
            h.progress = now;
        }
        tracing::debug!(service = %self.name, why, "re-creating the subscriber port");
        self.degraded.store(false, Ordering::Relaxed);
        let fresh = create_subscriber(&self.service, &self.name, &self.degraded)?;
        if let Some(id) = self.ids.borrow_mut().last_mut() {
            *id = fresh.id().value().to_string(); // the subscriber's id is the last one
        }
        drop(self.subscriber.replace(fresh));
        share_files(&self.share, &self.ids.borrow())?;
        self.health.borrow_mut().last_share = Instant::now();
        Ok(())
    }

    /// Heals a broken data path: a failed connection (after [`HEAL_DELAY`], so the peer has
    /// shared its files), or a publisher that is there but nothing arrived for
    /// [`STALL_TIMEOUT`].
    fn heal(&self) -> Result<(), ShmError> {
        let (since_resub, since_progress, stall_after) = {
            let h = self.health.borrow();
            (
                h.last_resubscribe.elapsed(),
                h.progress.elapsed(),
                h.stall_after,
            )
        };
        if self.degraded.load(Ordering::Relaxed) && since_resub >= HEAL_DELAY {
            return self.resubscribe("a publisher connection failed");
        }
        if since_progress >= stall_after && self.publisher_count() > 0 {
            {
                let mut h = self.health.borrow_mut();
                h.stall_after = (h.stall_after * 2).min(HEAL_BACKOFF_MAX);
            }
            return self.resubscribe("a publisher is there but no fix arrived");
        }
        Ok(())
    }

    /// The pose service name this subscriber listens on.
    pub fn service_name(&self) -> &str {
        &self.name
    }

    /// Next queued fix (oldest first), copied out of shared memory; `None` when the queue is empty.
    pub fn recv(&self) -> Result<Option<PoseFix>, ShmError> {
        loop {
            let before = self.publisher_count();
            let got = self
                .subscriber
                .borrow()
                .receive()
                .map(|s| s.map(|s| *s.payload()));
            self.share_if_changed(before)?;
            match got {
                Ok(Some(fix)) => {
                    let mut h = self.health.borrow_mut();
                    h.progress = Instant::now();
                    h.stall_after = STALL_TIMEOUT;
                    if h.last_fix == Some(fix) {
                        continue; // the repeat a reconnection delivered
                    }
                    h.last_fix = Some(fix);
                    return Ok(Some(fix));
                }
                Ok(None) => return Ok(None),
                Err(ReceiveError::ConnectionFailure(e)) => {
                    self.resubscribe(&format!("receive: {e:?}"))?;
                    return Ok(None);
                }
                Err(source) => {
                    return Err(ShmError::Receive {
                        name: self.name.clone(),
                        source,
                    });
                }
            }
        }
    }

    /// Drains the queue and returns only the newest fix, for consumers that want "latest".
    pub fn latest(&self) -> Result<Option<PoseFix>, ShmError> {
        let mut last = None;
        while let Some(f) = self.recv()? {
            last = Some(f);
        }
        Ok(last)
    }

    /// Number of publishers (0 or 1) currently on the service: 0 means the daemon is not running.
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The event listener, for attaching to an application's own [`WaitSet`].
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Blocks until a fix is queued, the timeout passes (`None` = forever), a termination signal
    /// arrives or the publisher goes away; consumes the event notifications it wakes on.
    pub fn wait(&self, timeout: Option<Duration>) -> Result<WaitOutcome, ShmError> {
        let wait_err = |detail: String| ShmError::Wait {
            name: self.name.clone(),
            detail,
        };
        if self.has_samples()? {
            return Ok(WaitOutcome::Ready);
        }
        let deadline = timeout.map(|t| Instant::now() + t);
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(self.signals)
            .create::<ipc::Service>()
            .map_err(|e: WaitSetCreateError| wait_err(format!("cannot create WaitSet: {e}")))?;
        let _guard =
            waitset
                .attach_notification(&self.listener)
                .map_err(|e: WaitSetAttachmentError| {
                    wait_err(format!("cannot attach listener to WaitSet: {e}"))
                })?;
        loop {
            let remaining = match deadline {
                None => Duration::MAX,
                Some(d) => {
                    let now = Instant::now();
                    if now >= d {
                        return Ok(WaitOutcome::Timeout);
                    }
                    d - now
                }
            };
            // Events wake us at once; the bounded sleep is the safety net for a lost wake-up
            // (a notifier that could not reach our listener, e.g. while another user's files
            // were still being shared): samples are then found by the next check.
            let remaining = remaining.min(RECHECK_INTERVAL);
            let mut gone = false;
            let mut listen_err = None;
            let result = waitset
                .wait_and_process_once_with_timeout(
                    |_id| {
                        if let Err(e) = self.drain_events(&mut gone) {
                            listen_err = Some(e);
                            return CallbackProgression::Stop;
                        }
                        CallbackProgression::Continue
                    },
                    remaining,
                )
                .map_err(|e: WaitSetRunError| wait_err(format!("WaitSet failed: {e}")))?;
            if let Some(e) = listen_err {
                return Err(wait_err(format!("listener failed: {e}")));
            }
            match result {
                WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest => {
                    return Ok(WaitOutcome::Interrupted);
                }
                WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {}
            }
            if self.has_samples()? {
                return Ok(WaitOutcome::Ready);
            }
            if gone {
                return Ok(WaitOutcome::PublisherGone);
            }
        }
    }

    fn drain_events(&self, gone: &mut bool) -> Result<(), ListenerWaitError> {
        self.listener.try_wait(|activation| {
            let id = activation.id.as_value();
            if id == EVENT_PUBLISHER_STOPPED || id == EVENT_PUBLISHER_DEAD {
                *gone = true;
            }
        })?;
        Ok(())
    }

    fn has_samples(&self) -> Result<bool, ShmError> {
        self.heal()?;
        let before = self.publisher_count();
        let r = self.subscriber.borrow().has_samples();
        self.share_if_changed(before)?;
        match r {
            Ok(b) => Ok(b),
            Err(e) => {
                self.resubscribe(&format!("has_samples: {e:?}"))?;
                Ok(false)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_service_name_rule() {
        assert_eq!(
            event_service_name(POSE_SERVICE_NAME),
            POSE_EVENT_SERVICE_NAME
        );
        assert_eq!(event_service_name("robot7/pose"), "robot7/pose/event");
    }

    #[test]
    fn bad_service_name_is_a_clear_error() {
        let node = create_node("wifiloc-unit-badname", SignalHandlingMode::Disabled);
        let Ok(node) = node else {
            panic!("node creation failed: {:?}", node.err());
        };
        match open_pose_service(&node, "") {
            Err(e @ ShmError::ServiceName { .. }) => {
                assert!(e.to_string().contains("invalid iceoryx2 service name"));
            }
            other => panic!("expected ServiceName error, got {other:?}"),
        }
    }
}
