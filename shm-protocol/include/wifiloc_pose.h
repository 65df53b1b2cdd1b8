/*
 * wifiloc_pose.h — C/C++ view of the wifiloc pose message published over iceoryx2.
 *
 * This is the ABI twin of `shm_protocol::PoseFix` (shm-protocol/src/pose.rs). The test
 * shm-protocol/tests/c_abi.rs compiles this header and checks sizeof, alignof and the offset of
 * every field against the Rust struct, so the two cannot drift apart silently. Any layout
 * change bumps WIFILOC_POSE_FIX_TYPE_NAME / WIFILOC_POSE_FIX_ABI_VERSION.
 *
 * Units: metres, degrees, nanoseconds, dB. Position fields are NaN when status is
 * WIFILOC_FIX_STATUS_NO_FIX. x/y/z are the map's local ENU frame (x east, y north, z up).
 *
 * Subscribing with the iceoryx2 C bindings (iox2/iceoryx2.h), in outline:
 *
 *   iox2_service_builder_pub_sub_set_payload_type_details(&builder,
 *       iox2_type_variant_e_FIXED_SIZE,
 *       WIFILOC_POSE_FIX_TYPE_NAME, strlen(WIFILOC_POSE_FIX_TYPE_NAME),
 *       sizeof(wifiloc_pose_fix_t), alignof(wifiloc_pose_fix_t));
 *   // leave the user header unset: the Rust side uses no user header (`()`)
 *   // the same QoS as Rust (open only: the daemon alone creates the services, so their
 *   // files are its own, shared with its group; while the open fails with DOES_NOT_EXIST,
 *   // or with INSUFFICIENT_PERMISSIONS for up to ~2 s right after the daemon created them,
 *   // retry every ~150 ms):
 *   iox2_service_builder_pub_sub_set_history_size(&builder, WIFILOC_HISTORY_SIZE);
 *   iox2_service_builder_pub_sub_set_subscriber_max_buffer_size(&builder, WIFILOC_SUBSCRIBER_MAX_BUFFER_SIZE);
 *   iox2_service_builder_pub_sub_set_subscriber_max_borrowed_samples(&builder, WIFILOC_SUBSCRIBER_MAX_BORROWED_SAMPLES);
 *   iox2_service_builder_pub_sub_set_enable_safe_overflow(&builder, true);
 *   iox2_service_builder_pub_sub_set_max_publishers(&builder, WIFILOC_MAX_PUBLISHERS);
 *   iox2_service_builder_pub_sub_set_max_subscribers(&builder, WIFILOC_MAX_SUBSCRIBERS);
 *   iox2_service_builder_pub_sub_set_max_nodes(&builder, WIFILOC_MAX_NODES);
 *   iox2_service_builder_pub_sub_open(builder, NULL, &service);
 *
 * then block on a listener of the event service WIFILOC_POSE_EVENT_SERVICE_NAME (pose service
 * name + WIFILOC_EVENT_SERVICE_SUFFIX; event id WIFILOC_EVENT_NEW_FIX after every fix) and
 * drain the subscriber with iox2_subscriber_receive(). The event service QoS (open it too):
 * max notifiers WIFILOC_MAX_NOTIFIERS, max listeners WIFILOC_MAX_LISTENERS, max nodes
 * WIFILOC_MAX_NODES, event id max WIFILOC_EVENT_ID_MAX, notifier created/dropped/dead events
 * WIFILOC_EVENT_PUBLISHER_STARTED/STOPPED/DEAD.
 *
 * Readers must validate: status/reason may hold values a newer publisher added, and area_name
 * must be NUL-terminated within WIFILOC_AREA_NAME_CAPACITY bytes before being used as a string.
 */
#ifndef WIFILOC_POSE_H
#define WIFILOC_POSE_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* iceoryx2 payload type name; must equal the Rust #[type_name] attribute. */
#define WIFILOC_POSE_FIX_TYPE_NAME "wifiloc::PoseFix::v1"
#define WIFILOC_POSE_FIX_ABI_VERSION 1u

#define WIFILOC_AREA_NAME_CAPACITY 64
#define WIFILOC_MAP_HASH_LEN 32

/* Service names. */
#define WIFILOC_POSE_SERVICE_NAME "wifiloc/pose"
#define WIFILOC_EVENT_SERVICE_SUFFIX "/event"
#define WIFILOC_POSE_EVENT_SERVICE_NAME "wifiloc/pose/event"

/* Publish-subscribe QoS. */
#define WIFILOC_HISTORY_SIZE 1
#define WIFILOC_SUBSCRIBER_MAX_BUFFER_SIZE 16
#define WIFILOC_SUBSCRIBER_BUFFER_SIZE 8
#define WIFILOC_SUBSCRIBER_MAX_BORROWED_SAMPLES 2
#define WIFILOC_MAX_PUBLISHERS 1
#define WIFILOC_MAX_SUBSCRIBERS 16
#define WIFILOC_MAX_NODES 24

/* Event service QoS and ids. */
#define WIFILOC_MAX_NOTIFIERS 1
#define WIFILOC_MAX_LISTENERS 16
#define WIFILOC_EVENT_NEW_FIX 1
#define WIFILOC_EVENT_PUBLISHER_STARTED 2
#define WIFILOC_EVENT_PUBLISHER_STOPPED 3
#define WIFILOC_EVENT_PUBLISHER_DEAD 4
#define WIFILOC_EVENT_ID_MAX 4

/* wifiloc_pose_fix_t.status (uint8_t). */
#define WIFILOC_FIX_STATUS_NO_FIX 0u
#define WIFILOC_FIX_STATUS_FIX 1u
#define WIFILOC_FIX_STATUS_DEGRADED 2u

/* wifiloc_pose_fix_t.reason (uint32_t). */
#define WIFILOC_FIX_REASON_OK 0u
#define WIFILOC_FIX_REASON_STARTING 1u
#define WIFILOC_FIX_REASON_NO_SCANS 2u
#define WIFILOC_FIX_REASON_TOO_FEW_APS 3u
#define WIFILOC_FIX_REASON_SCAN_FAILED 4u
#define WIFILOC_FIX_REASON_INTERFACE_DOWN 5u
#define WIFILOC_FIX_REASON_SOLVER_FAILED 6u
#define WIFILOC_FIX_REASON_OUTSIDE_MAP 7u
#define WIFILOC_FIX_REASON_HIGH_RESIDUAL 8u
#define WIFILOC_FIX_REASON_STALE_WINDOW 9u
#define WIFILOC_FIX_REASON_NO_MAP 10u

typedef struct wifiloc_pose_fix {
    uint64_t seq;                      /* +1 per message; a gap = missed fixes        */
    uint64_t stamp_boottime_ns;        /* fix time, CLOCK_BOOTTIME                    */
    uint64_t stamp_monotonic_ns;       /* fix time, CLOCK_MONOTONIC                   */
    int64_t stamp_unix_ns;             /* fix time, CLOCK_REALTIME (logs only)        */
    uint64_t window_start_boottime_ns; /* oldest scan in the window, CLOCK_BOOTTIME   */
    uint64_t window_end_boottime_ns;   /* newest scan in the window, CLOCK_BOOTTIME   */
    double x_m;                        /* east, map frame                             */
    double y_m;                        /* north, map frame                            */
    double z_m;                        /* up, map frame (level height)                */
    double lat_deg;                    /* WGS84                                       */
    double lon_deg;                    /* WGS84                                       */
    double alt_m;                      /* above the map origin                        */
    double cov_xx;                     /* m^2                                         */
    double cov_xy;                     /* m^2                                         */
    double cov_yy;                     /* m^2                                         */
    double cov_zz;                     /* m^2, from the floor decision                */
    double residual_rms_db;            /* RSSI residual RMS of the solution           */
    uint8_t map_hash[WIFILOC_MAP_HASH_LEN]; /* SHA-256 of the map file               */
    int32_t level;                     /* floor (osmAG level)                         */
    float level_confidence;            /* P(level is right), 0..1                     */
    uint32_t window_scans;             /* scans in the window                         */
    uint32_t aps_used;                 /* map APs used by the solver                  */
    uint32_t aps_heard;                /* distinct BSSIDs heard in the window         */
    uint32_t reason;                   /* WIFILOC_FIX_REASON_*                        */
    uint8_t status;                    /* WIFILOC_FIX_STATUS_*                        */
    uint8_t reserved[3];               /* zero                                        */
    uint32_t abi_version;              /* WIFILOC_POSE_FIX_ABI_VERSION of publisher   */
    char area_name[WIFILOC_AREA_NAME_CAPACITY]; /* NUL-terminated UTF-8, "" = unknown */
} wifiloc_pose_fix_t;

#ifdef __cplusplus
static_assert(sizeof(wifiloc_pose_fix_t) == 264, "wifiloc_pose_fix_t layout changed");
static_assert(alignof(wifiloc_pose_fix_t) == 8, "wifiloc_pose_fix_t alignment changed");
#elif defined(__STDC_VERSION__) && __STDC_VERSION__ >= 201112L
_Static_assert(sizeof(wifiloc_pose_fix_t) == 264, "wifiloc_pose_fix_t layout changed");
_Static_assert(_Alignof(wifiloc_pose_fix_t) == 8, "wifiloc_pose_fix_t alignment changed");
#endif

#ifdef __cplusplus
}
#endif

#endif /* WIFILOC_POSE_H */
