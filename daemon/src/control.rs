//! The status socket: a Unix stream socket speaking [`crate::proto`]'s line protocol.
//!
//! One thread accepts; one thread per client (at most [`MAX_CLIENTS`]) reads requests with a
//! bounded buffer and an idle timeout. Nothing a client sends can take the daemon down: every
//! bad line gets an error reply, an oversized one closes that client only. The daemon's side
//! is a [`Handler`], so the server can be tested without a daemon.

use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{FileTypeExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};

use crate::proto::{
    Command, ErrorCode, Event, Greeting, MAX_REQUEST_BYTES, ProtoError, Reply, Request,
    encode_request, parse_request,
};

/// Most clients served at once; more get a `busy` error (bounds threads and memory).
pub const MAX_CLIENTS: u32 = 32;
/// A client that sends nothing for this long (outside `watch`) is disconnected.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(60);
/// How often blocked threads look at the stop flag (bounds shutdown time).
const POLL: Duration = Duration::from_millis(100);
/// A client that does not read its replies for this long is disconnected.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// What the socket asks of the daemon.
pub trait Handler: Send + Sync + 'static {
    /// The `status` result.
    fn status(&self) -> serde_json::Value;
    /// The last fix, if any.
    fn pose(&self) -> Option<serde_json::Value>;
    /// The `aps` result.
    fn aps(&self) -> serde_json::Value;
    /// Re-reads the map; Ok carries the new map's description, Err why it was rejected.
    fn reload(&self) -> Result<serde_json::Value, String>;
    /// A stream of fix JSON values for `watch` (the sender side drops slow watchers' lines).
    fn watch(&self) -> Receiver<Arc<serde_json::Value>>;
    /// Tells the handler how many clients are connected (for `status`).
    fn set_clients(&self, _n: u32) {}
}

/// Why the socket could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// Another daemon answers on the socket.
    #[error(
        "another wifiloc daemon is already serving {0} (stop it first, or use another --socket)"
    )]
    InUse(PathBuf),
    /// Something that is not a socket is in the way.
    #[error("{0} exists and is not a socket; refusing to remove it")]
    NotASocket(PathBuf),
    /// An I/O error, with what we were doing.
    #[error("status socket {path}: cannot {what}: {source}")]
    Io {
        /// The socket path.
        path: PathBuf,
        /// What failed.
        what: &'static str,
        /// Why.
        source: io::Error,
    },
}

fn io_err<'a>(path: &'a Path, what: &'static str) -> impl FnOnce(io::Error) -> ControlError + 'a {
    move |source| ControlError::Io {
        path: path.to_path_buf(),
        what,
        source,
    }
}

/// A bound status socket; removes its file when dropped.
#[derive(Debug)]
pub struct ControlSocket {
    listener: UnixListener,
    path: PathBuf,
    max_clients: u32,
    idle: Duration,
}

impl ControlSocket {
    /// Binds `path` with mode 0660. A stale socket file (no one answers) is removed first; a
    /// live one is an error, so two daemons never fight over one socket.
    pub fn bind(path: &Path) -> Result<ControlSocket, ControlError> {
        if let Ok(meta) = std::fs::symlink_metadata(path) {
            if !meta.file_type().is_socket() {
                return Err(ControlError::NotASocket(path.to_path_buf()));
            }
            match UnixStream::connect(path) {
                Ok(_) => return Err(ControlError::InUse(path.to_path_buf())),
                Err(_) => {
                    tracing::info!(path = %path.display(), "removing stale status socket");
                    std::fs::remove_file(path).map_err(io_err(path, "remove stale socket"))?;
                }
            }
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io_err(path, "create its directory"))?;
        }
        let listener = UnixListener::bind(path).map_err(io_err(path, "bind"))?;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660))
            .map_err(io_err(path, "set mode 0660"))?;
        listener
            .set_nonblocking(true)
            .map_err(io_err(path, "set non-blocking"))?;
        Ok(ControlSocket {
            listener,
            path: path.to_path_buf(),
            max_clients: MAX_CLIENTS,
            idle: IDLE_TIMEOUT,
        })
    }

    /// Other limits than [`MAX_CLIENTS`] and [`IDLE_TIMEOUT`] (tests use small ones).
    pub fn with_limits(mut self, max_clients: u32, idle: Duration) -> ControlSocket {
        self.max_clients = max_clients;
        self.idle = idle;
        self
    }

    /// The socket's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Serves clients on a new thread until `stop` is set; the thread returns within about
    /// 100 ms of that, telling connected clients goodbye.
    pub fn serve(
        self,
        handler: Arc<dyn Handler>,
        stop: Arc<AtomicBool>,
    ) -> io::Result<JoinHandle<()>> {
        std::thread::Builder::new()
            .name("wifiloc-control".into())
            .spawn(move || self.accept_loop(handler, stop))
    }

    fn accept_loop(self, handler: Arc<dyn Handler>, stop: Arc<AtomicBool>) {
        let clients = Arc::new(AtomicU32::new(0));
        let mut workers: Vec<JoinHandle<()>> = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            if !poll_readable(self.listener.as_raw_fd(), POLL) {
                workers.retain(|w| !w.is_finished());
                continue;
            }
            match self.listener.accept() {
                Ok((stream, _)) => {
                    let n = clients.fetch_add(1, Ordering::SeqCst) + 1;
                    handler.set_clients(n);
                    if n > self.max_clients {
                        let mut s = stream;
                        let _ = s.set_write_timeout(Some(WRITE_TIMEOUT));
                        let _ = write_line(
                            &mut s,
                            &Reply::err(
                                None,
                                ErrorCode::Busy,
                                format!(
                                    "too many clients (at most {}); try again",
                                    self.max_clients
                                ),
                            ),
                        );
                        let n = clients.fetch_sub(1, Ordering::SeqCst) - 1;
                        handler.set_clients(n);
                        continue;
                    }
                    let (h, st, cl) = (handler.clone(), stop.clone(), clients.clone());
                    let idle = self.idle;
                    let spawned = std::thread::Builder::new()
                        .name("wifiloc-client".into())
                        .spawn(move || {
                            if let Err(e) = serve_client(stream, &*h, &st, idle) {
                                tracing::debug!(error = %e, "status client ended with an error");
                            }
                            let n = cl.fetch_sub(1, Ordering::SeqCst) - 1;
                            h.set_clients(n);
                        });
                    match spawned {
                        Ok(w) => workers.push(w),
                        Err(e) => {
                            tracing::warn!(error = %e, "cannot start a status client thread");
                            let n = clients.fetch_sub(1, Ordering::SeqCst) - 1;
                            handler.set_clients(n);
                        }
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) => {
                    tracing::warn!(error = %e, "status socket accept failed");
                    std::thread::sleep(POLL);
                }
            }
        }
        for w in workers {
            let _ = w.join();
        }
        // `self` drops here and removes the socket file.
    }
}

impl Drop for ControlSocket {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Waits until `fd` is readable or `timeout` passes.
fn poll_readable(fd: i32, timeout: Duration) -> bool {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = i32::try_from(timeout.as_millis()).unwrap_or(i32::MAX);
    // SAFETY: `pfd` is a valid pollfd for the duration of the call and nfds is 1.
    let r = unsafe { libc::poll(&mut pfd, 1, ms) };
    r > 0
}

fn write_line<T: serde::Serialize>(w: &mut impl Write, v: &T) -> io::Result<()> {
    let mut s = serde_json::to_string(v).map_err(io::Error::other)?;
    s.push('\n');
    w.write_all(s.as_bytes())
}

/// Result of feeding bytes to a [`LineBuffer`].
#[derive(Debug, PartialEq, Eq)]
pub enum Line {
    /// A complete line (without its newline).
    Complete(Vec<u8>),
    /// The pending line is longer than [`MAX_REQUEST_BYTES`].
    TooLong(usize),
}

/// Splits a byte stream into request lines with a hard bound on the pending line.
#[derive(Debug, Default)]
pub struct LineBuffer {
    buf: Vec<u8>,
}

impl LineBuffer {
    /// Appends bytes; returns the complete lines (and at most one `TooLong`, after which the
    /// caller must close the connection since the stream cannot be resynchronised).
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Line> {
        let mut out = Vec::new();
        for &b in bytes {
            if b == b'\n' {
                out.push(Line::Complete(std::mem::take(&mut self.buf)));
            } else {
                self.buf.push(b);
                if self.buf.len() > MAX_REQUEST_BYTES + 1 {
                    out.push(Line::TooLong(self.buf.len()));
                    self.buf.clear();
                    return out;
                }
            }
        }
        out
    }
}

fn serve_client(
    mut stream: UnixStream,
    h: &dyn Handler,
    stop: &AtomicBool,
    idle: Duration,
) -> io::Result<()> {
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(POLL))?;
    stream.set_write_timeout(Some(WRITE_TIMEOUT))?;
    write_line(&mut stream, &Greeting::current())?;
    let mut lines = LineBuffer::default();
    let mut chunk = [0u8; 512];
    let mut last_activity = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) {
            let bye: Event<()> = Event::Bye {
                reason: ErrorCode::ShuttingDown,
            };
            let _ = write_line(&mut stream, &bye);
            return Ok(());
        }
        let n = match stream.read(&mut chunk) {
            Ok(0) => return Ok(()),
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                if last_activity.elapsed() > idle {
                    let bye: Event<()> = Event::Bye {
                        reason: ErrorCode::Idle,
                    };
                    let _ = write_line(&mut stream, &bye);
                    return Ok(());
                }
                continue;
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        last_activity = Instant::now();
        for line in lines.feed(&chunk[..n]) {
            match line {
                Line::TooLong(len) => {
                    let e = ProtoError::TooLong(len);
                    write_line(&mut stream, &Reply::err(None, e.code(), e.to_string()))?;
                    return Ok(());
                }
                Line::Complete(bytes) => match parse_request(&bytes) {
                    Err(ProtoError::Empty) => {}
                    Err(e) => write_line(&mut stream, &Reply::err(None, e.code(), e.to_string()))?,
                    Ok(req) if req.cmd == Command::Watch => {
                        let rx = h.watch();
                        write_line(&mut stream, &Reply::ok(&req, serde_json::json!({})))?;
                        return stream_fixes(stream, rx, stop);
                    }
                    Ok(req) => write_line(&mut stream, &answer(h, &req))?,
                },
            }
        }
    }
}

/// The reply to one (non-watch) request.
pub fn answer(h: &dyn Handler, req: &Request) -> Reply {
    match req.cmd {
        Command::Status => Reply::ok(req, h.status()),
        Command::Pose => match h.pose() {
            Some(p) => Reply::ok(req, p),
            None => Reply::err(
                Some(req),
                ErrorCode::NotAvailable,
                "no fix published yet (the first window is still filling)",
            ),
        },
        Command::Aps => Reply::ok(req, h.aps()),
        Command::Reload => match h.reload() {
            Ok(v) => Reply::ok(req, v),
            Err(e) => Reply::err(Some(req), ErrorCode::ReloadFailed, e),
        },
        Command::Help => Reply::ok(
            req,
            serde_json::to_value(Greeting::current()).unwrap_or_default(),
        ),
        Command::Watch => Reply::err(
            Some(req),
            ErrorCode::BadRequest,
            "watch is handled by the connection loop",
        ),
    }
}

fn stream_fixes(
    mut stream: UnixStream,
    rx: Receiver<Arc<serde_json::Value>>,
    stop: &AtomicBool,
) -> io::Result<()> {
    stream.set_nonblocking(true)?;
    let mut sink = [0u8; 256];
    loop {
        if stop.load(Ordering::Relaxed) {
            let bye: Event<()> = Event::Bye {
                reason: ErrorCode::ShuttingDown,
            };
            stream.set_nonblocking(false)?;
            let _ = write_line(&mut stream, &bye);
            return Ok(());
        }
        match rx.recv_timeout(POLL) {
            Ok(fix) => {
                stream.set_nonblocking(false)?;
                write_line(&mut stream, &Event::Fix { fix: &*fix })?;
                stream.set_nonblocking(true)?;
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        }
        // Notice a client that hung up even when no fixes flow; discard what it sends.
        match stream.read(&mut sink) {
            Ok(0) => return Ok(()),
            Ok(_) => {}
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
}

/// Why a client request failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// Nobody listens on the socket.
    #[error(
        "cannot connect to the wifiloc daemon at {path}: {source} (is `wifiloc daemon` running? pass --socket PATH if it uses another socket)"
    )]
    Connect {
        /// The socket.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// Talking failed.
    #[error("status socket {path}: {source}")]
    Io {
        /// The socket.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// The daemon said something we don't understand.
    #[error("status socket {path}: unexpected reply {line:?}: {msg}")]
    Protocol {
        /// The socket.
        path: PathBuf,
        /// The offending line.
        line: String,
        /// What was wrong.
        msg: String,
    },
}

/// A connected client: greeting read, ready for requests.
#[derive(Debug)]
pub struct Client {
    path: PathBuf,
    reader: io::BufReader<UnixStream>,
    writer: UnixStream,
    /// The daemon's greeting.
    pub greeting: Greeting,
}

impl Client {
    /// Connects and reads the greeting; `timeout` bounds every read and write.
    pub fn connect(path: &Path, timeout: Duration) -> Result<Client, ClientError> {
        let stream = UnixStream::connect(path).map_err(|source| ClientError::Connect {
            path: path.to_path_buf(),
            source,
        })?;
        let io = |source| ClientError::Io {
            path: path.to_path_buf(),
            source,
        };
        stream.set_read_timeout(Some(timeout)).map_err(io)?;
        stream.set_write_timeout(Some(timeout)).map_err(io)?;
        let writer = stream.try_clone().map_err(io)?;
        let mut c = Client {
            path: path.to_path_buf(),
            reader: io::BufReader::new(stream),
            writer,
            greeting: Greeting::current(),
        };
        c.greeting = c.read_json()?;
        Ok(c)
    }

    /// Reads one JSON line.
    pub fn read_json<T: serde::de::DeserializeOwned>(&mut self) -> Result<T, ClientError> {
        use std::io::BufRead;
        let mut line = String::new();
        let n = self
            .reader
            .read_line(&mut line)
            .map_err(|source| ClientError::Io {
                path: self.path.clone(),
                source,
            })?;
        if n == 0 {
            return Err(ClientError::Io {
                path: self.path.clone(),
                source: io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "the daemon closed the connection",
                ),
            });
        }
        serde_json::from_str(&line).map_err(|e| ClientError::Protocol {
            path: self.path.clone(),
            line: line.trim_end().to_string(),
            msg: e.to_string(),
        })
    }

    /// Sends one request and reads its reply.
    pub fn request(&mut self, cmd: Command) -> Result<Reply, ClientError> {
        let mut line = encode_request(&Request { cmd, id: None });
        line.push('\n');
        self.writer
            .write_all(line.as_bytes())
            .map_err(|source| ClientError::Io {
                path: self.path.clone(),
                source,
            })?;
        self.read_json()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use std::io::BufRead;
    use std::sync::Mutex;

    struct Fake {
        tx: Mutex<Vec<crossbeam_channel::Sender<Arc<serde_json::Value>>>>,
        reloads: AtomicU32,
    }

    impl Handler for Fake {
        fn status(&self) -> serde_json::Value {
            serde_json::json!({"state": "running"})
        }
        fn pose(&self) -> Option<serde_json::Value> {
            None
        }
        fn aps(&self) -> serde_json::Value {
            serde_json::json!([])
        }
        fn reload(&self) -> Result<serde_json::Value, String> {
            if self.reloads.fetch_add(1, Ordering::SeqCst) == 0 {
                Ok(serde_json::json!({"hash": "ab"}))
            } else {
                Err("map.osm line 3: bad".into())
            }
        }
        fn watch(&self) -> Receiver<Arc<serde_json::Value>> {
            let (tx, rx) = crossbeam_channel::bounded(4);
            if let Ok(mut v) = self.tx.lock() {
                v.push(tx);
            }
            rx
        }
    }

    fn start() -> (
        tempfile::TempDir,
        PathBuf,
        Arc<Fake>,
        Arc<AtomicBool>,
        JoinHandle<()>,
    ) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.sock");
        let sock = ControlSocket::bind(&path).unwrap();
        let fake = Arc::new(Fake {
            tx: Mutex::new(Vec::new()),
            reloads: AtomicU32::new(0),
        });
        let stop = Arc::new(AtomicBool::new(false));
        let t = sock.serve(fake.clone(), stop.clone()).unwrap();
        (dir, path, fake, stop, t)
    }

    fn raw(path: &Path) -> (io::BufReader<UnixStream>, UnixStream) {
        let s = UnixStream::connect(path).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let w = s.try_clone().unwrap();
        let mut r = io::BufReader::new(s);
        let mut greeting = String::new();
        r.read_line(&mut greeting).unwrap();
        assert!(greeting.contains("\"protocol\":1"), "{greeting}");
        (r, w)
    }

    fn reply(r: &mut io::BufReader<UnixStream>) -> serde_json::Value {
        let mut l = String::new();
        r.read_line(&mut l).unwrap();
        serde_json::from_str(&l).unwrap()
    }

    #[test]
    fn requests_errors_and_reload() {
        let (_d, path, _f, stop, t) = start();
        let meta = std::fs::metadata(&path).unwrap();
        assert_eq!(meta.permissions().mode() & 0o777, 0o660);
        let mut c = Client::connect(&path, Duration::from_secs(10)).unwrap();
        assert_eq!(c.greeting.protocol, 1);
        let r = c.request(Command::Status).unwrap();
        assert!(r.ok);
        assert_eq!(r.result.unwrap()["state"], "running");
        let r = c.request(Command::Pose).unwrap();
        assert_eq!(r.error.unwrap().code, ErrorCode::NotAvailable);
        assert!(c.request(Command::Reload).unwrap().ok);
        let r = c.request(Command::Reload).unwrap();
        assert_eq!(r.error.unwrap().code, ErrorCode::ReloadFailed);

        let (mut r, mut w) = raw(&path);
        w.write_all(b"\n{\"cmd\":\"nope\",\"id\":4}\nstatus\n\xff\n")
            .unwrap();
        assert_eq!(reply(&mut r)["error"]["code"], "unknown_command");
        assert_eq!(reply(&mut r)["ok"], true);
        assert_eq!(reply(&mut r)["error"]["code"], "bad_encoding");
        // an oversized line gets an error and only that client is closed
        w.write_all(&vec![b'a'; 5000]).unwrap();
        assert_eq!(reply(&mut r)["error"]["code"], "too_long");
        let mut rest = String::new();
        // closed: EOF, or a reset because our surplus bytes were still unread
        match r.read_line(&mut rest) {
            Ok(n) => assert_eq!(n, 0, "{rest}"),
            Err(e) => assert_eq!(e.kind(), io::ErrorKind::ConnectionReset),
        }
        // the daemon still serves others
        assert!(c.request(Command::Aps).unwrap().ok);

        stop.store(true, Ordering::SeqCst);
        t.join().unwrap();
        assert!(!path.exists(), "socket file removed on shutdown");
    }

    #[test]
    fn watch_streams_and_many_clients() {
        let (_d, path, fake, stop, t) = start();
        let mut watchers: Vec<_> = (0..5)
            .map(|_| {
                let (mut r, mut w) = raw(&path);
                w.write_all(b"watch\n").unwrap();
                assert_eq!(reply(&mut r)["ok"], true);
                (r, w)
            })
            .collect();
        let senders = fake.tx.lock().unwrap().clone();
        assert_eq!(senders.len(), 5);
        for s in &senders {
            s.send(Arc::new(serde_json::json!({"seq": 9}))).unwrap();
        }
        for (r, _) in &mut watchers {
            let v = reply(r);
            assert_eq!(v["event"], "fix");
            assert_eq!(v["fix"]["seq"], 9);
        }
        stop.store(true, Ordering::SeqCst);
        for (r, _) in &mut watchers {
            assert_eq!(reply(r)["event"], "bye");
        }
        t.join().unwrap();
    }

    #[test]
    fn live_socket_is_refused_stale_one_replaced() {
        let (_d, path, _f, stop, t) = start();
        assert!(matches!(
            ControlSocket::bind(&path),
            Err(ControlError::InUse(_))
        ));
        stop.store(true, Ordering::SeqCst);
        t.join().unwrap();
        // a stale socket file (bound, then its owner gone without cleanup)
        let l = UnixListener::bind(&path).unwrap();
        drop(l);
        assert!(path.exists());
        let s = ControlSocket::bind(&path).unwrap();
        drop(s);
        std::fs::write(&path, "not a socket").unwrap();
        assert!(matches!(
            ControlSocket::bind(&path),
            Err(ControlError::NotASocket(_))
        ));
    }

    #[test]
    fn busy_and_idle_clients_are_told_why() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.sock");
        let sock = ControlSocket::bind(&path)
            .unwrap()
            .with_limits(2, Duration::from_millis(300));
        let fake = Arc::new(Fake {
            tx: Mutex::new(Vec::new()),
            reloads: AtomicU32::new(0),
        });
        let stop = Arc::new(AtomicBool::new(false));
        let t = sock.serve(fake, stop.clone()).unwrap();
        let (mut r1, _w1) = raw(&path);
        let (_r2, _w2) = raw(&path);
        // The third client gets `busy` instead of a greeting.
        let s = UnixStream::connect(&path).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut r3 = io::BufReader::new(s);
        assert_eq!(reply(&mut r3)["error"]["code"], "busy");
        // An idle client is told so, then closed.
        assert_eq!(reply(&mut r1)["reason"], "idle");
        stop.store(true, Ordering::SeqCst);
        t.join().unwrap();
    }

    #[test]
    fn line_buffer_bounds() {
        let mut b = LineBuffer::default();
        assert_eq!(b.feed(b"sta"), vec![]);
        assert_eq!(b.feed(b"tus\npo"), vec![Line::Complete(b"status".to_vec())]);
        assert_eq!(b.feed(b"se\n"), vec![Line::Complete(b"pose".to_vec())]);
        let out = b.feed(&vec![b'x'; MAX_REQUEST_BYTES + 10]);
        assert!(matches!(out.as_slice(), [Line::TooLong(_)]));
    }
}
