//! The wifiloc pose ABI: what the daemon publishes over iceoryx2 and what C, C++ and Rust
//! subscribers compile against.
//!
//! * [`PoseFix`]: the `#[repr(C)]` message (264 bytes, align 8, type name
//!   [`POSE_FIX_TYPE_NAME`]); `include/wifiloc_pose.h` is its C twin, checked field by field by
//!   `tests/c_abi.rs`.
//! * [`service`]: service names, QoS constants and open helpers shared by publisher and
//!   subscribers, plus [`PosePublisher`] / [`PoseSubscriber`].
//! * [`clock`]: the BOOTTIME / MONOTONIC / REALTIME stamps a fix carries.
//!
//! ```no_run
//! use shm_protocol::{
//!     Connect, GroupSharing, POSE_SERVICE_NAME, PoseSubscriber, WaitOutcome, create_node,
//! };
//! use iceoryx2::prelude::SignalHandlingMode;
//! # fn main() -> Result<(), shm_protocol::ShmError> {
//! let node = create_node("my-nav-stack", SignalHandlingMode::HandleTerminationRequests)?;
//! // only the daemon creates the service: wait for it (None = no timeout; Ctrl-C ends it)
//! let sub = match PoseSubscriber::wait_for_daemon(&node, POSE_SERVICE_NAME, GroupSharing::Auto, None)? {
//!     Connect::Connected(sub) => sub,
//!     Connect::Timeout | Connect::Interrupted => return Ok(()),
//! };
//! while sub.wait(None)? != WaitOutcome::Interrupted {
//!     while let Some(fix) = sub.recv()? {
//!         println!("{} {:?} {} {}", fix.seq, fix.status(), fix.lat_deg, fix.lon_deg);
//!     }
//! }
//! # Ok(())
//! # }
//! ```

pub mod access;
pub mod clock;
pub mod pose;
pub mod service;

pub use access::{GroupShare, GroupSharing};
pub use clock::Stamps;
pub use pose::{
    AREA_NAME_CAPACITY, AreaNameError, DecodeError, FixReason, FixStatus, FixSummary, MAP_HASH_LEN,
    POSE_FIX_ABI_VERSION, POSE_FIX_SIZE, POSE_FIX_TYPE_NAME, PoseFix, UnknownValue,
};
pub use service::{
    Connect, EVENT_ID_MAX, EVENT_NEW_FIX, EVENT_PUBLISHER_DEAD, EVENT_PUBLISHER_STARTED,
    EVENT_PUBLISHER_STOPPED, EVENT_SERVICE_SUFFIX, HISTORY_SIZE, MAX_LISTENERS, MAX_NODES,
    MAX_NOTIFIERS, MAX_PUBLISHERS, MAX_SUBSCRIBERS, OPEN_RETRY, PERMISSION_GRACE,
    POSE_EVENT_SERVICE_NAME, POSE_SERVICE_NAME, PoseEventService, PosePublisher, PoseService,
    PoseSubscriber, SUBSCRIBER_BUFFER_SIZE, SUBSCRIBER_MAX_BORROWED_SAMPLES,
    SUBSCRIBER_MAX_BUFFER_SIZE, ShmError, WaitOutcome, create_node, create_node_with,
    event_service_name, open_pose_event_service, open_pose_service,
};

/// Re-export so users need not depend on the exact iceoryx2 version themselves.
pub use iceoryx2;
