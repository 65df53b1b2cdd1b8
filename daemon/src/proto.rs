//! The status socket's line protocol, as pure data and pure functions (no I/O).
//!
//! One JSON object per line both ways. On connect the daemon sends a [`Greeting`]. A request is
//! `{"cmd":"status","id":7}` (the `id` is optional and echoed back) or, for people typing into
//! `socat`, a bare word such as `status`. Every request gets one [`Reply`]: `{"ok":true,...,
//! "result":{..}}` or `{"ok":false,...,"error":{"code":"unknown_command","message":".."}}`.
//! After `watch` the daemon streams [`Event`] lines until the client hangs up.
//!
//! This file depends on serde only, so the fuzz target can include it unchanged.

use serde::{Deserialize, Serialize};

/// Bumped when a reply changes incompatibly, so clients can refuse a daemon they don't speak.
pub const PROTOCOL_VERSION: u32 = 1;
/// Longest request line (bytes, without the newline): requests are tiny; anything longer is
/// a confused or hostile client, and bounding it bounds the daemon's memory per client.
pub const MAX_REQUEST_BYTES: usize = 1024;
/// Longest string `id` we echo back.
pub const MAX_ID_LEN: usize = 64;

/// What a client can ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    /// Daemon state, counters, last fix and error, window and map identity.
    Status,
    /// The last fix only.
    Pose,
    /// The APs heard in the last window, with the map AP each matched.
    Aps,
    /// Re-read the map (like SIGHUP); the reply says whether the new map was taken.
    Reload,
    /// Stream every new fix as an [`Event`] line.
    Watch,
    /// List the commands.
    Help,
}

impl Command {
    /// Every command with its wire name.
    pub const ALL: [(&'static str, Command); 6] = [
        ("status", Command::Status),
        ("pose", Command::Pose),
        ("aps", Command::Aps),
        ("reload", Command::Reload),
        ("watch", Command::Watch),
        ("help", Command::Help),
    ];

    /// The wire name.
    pub fn name(self) -> &'static str {
        match self {
            Command::Status => "status",
            Command::Pose => "pose",
            Command::Aps => "aps",
            Command::Reload => "reload",
            Command::Watch => "watch",
            Command::Help => "help",
        }
    }

    fn from_name(s: &str) -> Option<Command> {
        Command::ALL.iter().find(|(n, _)| *n == s).map(|(_, c)| *c)
    }
}

/// A client's correlation id, echoed in the reply.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RequestId {
    /// A number.
    Num(u64),
    /// A short string.
    Str(String),
}

/// One parsed request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// What is asked.
    pub cmd: Command,
    /// Echoed back.
    pub id: Option<RequestId>,
}

/// The JSON form of a request, before its command name is checked.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRequest {
    cmd: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    id: Option<RequestId>,
}

/// Stable error codes: clients switch on these, people read the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The line is longer than [`MAX_REQUEST_BYTES`].
    TooLong,
    /// The line is not UTF-8.
    BadEncoding,
    /// The line is not a valid request object.
    BadRequest,
    /// The command name is unknown.
    UnknownCommand,
    /// The daemon has too many clients.
    Busy,
    /// The client sent nothing for too long.
    Idle,
    /// The requested thing does not exist yet (e.g. no fix so far).
    NotAvailable,
    /// `reload` failed: the new map is invalid and the old one is kept.
    ReloadFailed,
    /// The daemon is shutting down.
    ShuttingDown,
}

/// Why a line is not a request; `code()` goes on the wire, `Display` is the message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtoError {
    /// An empty line (ignored by the server, not an error reply).
    #[error("empty request")]
    Empty,
    /// Too long.
    #[error("request is {0} bytes long: at most {MAX_REQUEST_BYTES} bytes per line")]
    TooLong(usize),
    /// Not UTF-8.
    #[error("request is not valid UTF-8")]
    BadEncoding,
    /// Not a valid JSON request.
    #[error("bad request: {0}; expected {{\"cmd\":\"status\"}} or a bare command word")]
    BadRequest(String),
    /// Unknown command.
    #[error("unknown command {0:?}: expected one of status, pose, aps, reload, watch, help")]
    UnknownCommand(String),
}

impl ProtoError {
    /// The error code for the reply.
    pub fn code(&self) -> ErrorCode {
        match self {
            ProtoError::Empty | ProtoError::BadRequest(_) => ErrorCode::BadRequest,
            ProtoError::TooLong(_) => ErrorCode::TooLong,
            ProtoError::BadEncoding => ErrorCode::BadEncoding,
            ProtoError::UnknownCommand(_) => ErrorCode::UnknownCommand,
        }
    }
}

/// Parses one request line (with or without its trailing newline). Never panics, for any bytes.
pub fn parse_request(line: &[u8]) -> Result<Request, ProtoError> {
    if line.len() > MAX_REQUEST_BYTES + 2 {
        return Err(ProtoError::TooLong(line.len()));
    }
    let text = std::str::from_utf8(line).map_err(|_| ProtoError::BadEncoding)?;
    let text = text.trim();
    if text.len() > MAX_REQUEST_BYTES {
        return Err(ProtoError::TooLong(text.len()));
    }
    if text.is_empty() {
        return Err(ProtoError::Empty);
    }
    if text.starts_with('{') {
        let raw: RawRequest =
            serde_json::from_str(text).map_err(|e| ProtoError::BadRequest(e.to_string()))?;
        if let Some(RequestId::Str(s)) = &raw.id
            && s.len() > MAX_ID_LEN
        {
            return Err(ProtoError::BadRequest(format!(
                "id is {} bytes long, at most {MAX_ID_LEN}",
                s.len()
            )));
        }
        let cmd = Command::from_name(&raw.cmd)
            .ok_or_else(|| ProtoError::UnknownCommand(truncate(&raw.cmd, 40)))?;
        Ok(Request { cmd, id: raw.id })
    } else {
        Command::from_name(text)
            .map(|cmd| Request { cmd, id: None })
            .ok_or_else(|| ProtoError::UnknownCommand(truncate(text, 40)))
    }
}

/// The JSON line a client sends for `req` (without the newline).
pub fn encode_request(req: &Request) -> String {
    let raw = RawRequest {
        cmd: req.cmd.name().to_string(),
        id: req.id.clone(),
    };
    serde_json::to_string(&raw).unwrap_or_else(|_| format!("{{\"cmd\":\"{}\"}}", req.cmd.name()))
}

fn truncate(s: &str, max: usize) -> String {
    match s.char_indices().nth(max) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s.to_string(),
    }
}

/// Sent once on connect: who is talking, and which protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Greeting {
    /// The daemon's version (crate version).
    pub wifiloc: String,
    /// [`PROTOCOL_VERSION`].
    pub protocol: u32,
    /// The commands understood.
    pub commands: Vec<String>,
}

impl Greeting {
    /// This build's greeting.
    pub fn current() -> Greeting {
        Greeting {
            wifiloc: env!("CARGO_PKG_VERSION").to_string(),
            protocol: PROTOCOL_VERSION,
            commands: Command::ALL.iter().map(|(n, _)| n.to_string()).collect(),
        }
    }
}

/// An error on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireError {
    /// Stable code.
    pub code: ErrorCode,
    /// Human message.
    pub message: String,
}

/// One reply line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reply {
    /// Whether the request succeeded.
    pub ok: bool,
    /// The request's id, echoed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<RequestId>,
    /// The command answered (absent when the request could not be parsed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmd: Option<Command>,
    /// The answer on success.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub result: Option<serde_json::Value>,
    /// The error on failure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<WireError>,
}

impl Reply {
    /// A success reply.
    pub fn ok(req: &Request, result: serde_json::Value) -> Reply {
        Reply {
            ok: true,
            id: req.id.clone(),
            cmd: Some(req.cmd),
            result: Some(result),
            error: None,
        }
    }

    /// A failure reply (`req` is `None` when the line could not be parsed).
    pub fn err(req: Option<&Request>, code: ErrorCode, message: impl Into<String>) -> Reply {
        Reply {
            ok: false,
            id: req.and_then(|r| r.id.clone()),
            cmd: req.map(|r| r.cmd),
            result: None,
            error: Some(WireError {
                code,
                message: message.into(),
            }),
        }
    }
}

/// A streamed line after `watch` (or the daemon saying goodbye); `F` is the fix type.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event<F> {
    /// A new fix (or no-fix) was published.
    Fix {
        /// The fix.
        fix: F,
    },
    /// The daemon closes the connection.
    Bye {
        /// Why (idle, shutting_down).
        reason: ErrorCode,
    },
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check(line: &str, expected: Result<Request, ErrorCode>) {
        let got = parse_request(line.as_bytes()).map_err(|e| e.code());
        assert_eq!(got, expected, "line {line:?}");
    }

    fn req(cmd: Command, id: Option<RequestId>) -> Result<Request, ErrorCode> {
        Ok(Request { cmd, id })
    }

    #[test]
    fn requests() {
        check("status\n", req(Command::Status, None));
        check("  pose \r\n", req(Command::Pose, None));
        check(r#"{"cmd":"aps"}"#, req(Command::Aps, None));
        check(
            r#"{"cmd":"reload","id":7}"#,
            req(Command::Reload, Some(RequestId::Num(7))),
        );
        check(
            r#"{"id":"x","cmd":"watch"}"#,
            req(Command::Watch, Some(RequestId::Str("x".into()))),
        );
        check("STATUS", Err(ErrorCode::UnknownCommand));
        check(r#"{"cmd":"reboot"}"#, Err(ErrorCode::UnknownCommand));
        check(r#"{"cmd":"status","extra":1}"#, Err(ErrorCode::BadRequest));
        check(r#"{"cmd":5}"#, Err(ErrorCode::BadRequest));
        check(r#"{"cmd":"status""#, Err(ErrorCode::BadRequest));
        check(r#"{"cmd":"status","id":-1}"#, Err(ErrorCode::BadRequest));
        check("", Err(ErrorCode::BadRequest));
        assert_eq!(parse_request(b"\n"), Err(ProtoError::Empty));
        assert_eq!(parse_request(b"\xff\xfe"), Err(ProtoError::BadEncoding));
        let long = format!(r#"{{"cmd":"status","id":"{}"}}"#, "a".repeat(2000));
        check(&long, Err(ErrorCode::TooLong));
        let long_id = format!(r#"{{"cmd":"status","id":"{}"}}"#, "a".repeat(100));
        check(&long_id, Err(ErrorCode::BadRequest));
    }

    #[test]
    fn error_messages_read_well() {
        let e = parse_request(b"reboot").unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown command \"reboot\": expected one of status, pose, aps, reload, watch, help"
        );
    }

    #[test]
    fn replies_round_trip() {
        let r = Request {
            cmd: Command::Pose,
            id: Some(RequestId::Num(3)),
        };
        let ok = Reply::ok(&r, serde_json::json!({"a": 1}));
        let s = serde_json::to_string(&ok).unwrap();
        assert_eq!(s, r#"{"ok":true,"id":3,"cmd":"pose","result":{"a":1}}"#);
        let back: Reply = serde_json::from_str(&s).unwrap();
        assert_eq!(back, ok);
        let e = Reply::err(None, ErrorCode::TooLong, "x");
        assert_eq!(
            serde_json::to_string(&e).unwrap(),
            r#"{"ok":false,"error":{"code":"too_long","message":"x"}}"#
        );
        let ev: Event<()> = Event::Bye {
            reason: ErrorCode::Idle,
        };
        assert_eq!(
            serde_json::to_string(&ev).unwrap(),
            r#"{"event":"bye","reason":"idle"}"#
        );
    }

    fn any_id() -> impl Strategy<Value = Option<RequestId>> {
        prop_oneof![
            Just(None),
            any::<u64>().prop_map(|n| Some(RequestId::Num(n))),
            "[ -~]{0,64}".prop_map(|s| Some(RequestId::Str(s))),
        ]
    }

    proptest! {
        #[test]
        fn never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
            let _ = parse_request(&bytes);
        }

        #[test]
        fn never_panics_on_json_like(s in r#"\{("cmd"|"id"|[a-z"]{0,8}|:|,|[0-9]{0,25}|\\u[0-9a-f]{4}| |\{|\}|\[|\]){0,20}"#) {
            let _ = parse_request(s.as_bytes());
        }

        #[test]
        fn encoded_requests_parse_back(i in 0usize..6, id in any_id()) {
            let r = Request { cmd: Command::ALL[i].1, id };
            let line = encode_request(&r) + "\n";
            prop_assert_eq!(parse_request(line.as_bytes()), Ok(r));
        }
    }
}
