//! The socket under hyper. Each request head is read whole and checked here
//! before hyper sees a byte of it, so that what hyper would refuse with an
//! empty body (a malformed head, a target too long, too many headers, two
//! `Content-Length` or `Host` headers, an unknown transfer coding, a body
//! declared over the limit) gets the API's JSON error instead, at once. A
//! body must arrive whole within one deadline (a trickle that resets a
//! per-read timer is still cut), an idle connection closes after the head
//! deadline, and a write that makes no progress for the write deadline (a
//! client that never reads) fails, which closes the connection.

use super::error::ErrorBody;
use axum::http::StatusCode;
use std::io;
use std::pin::Pin;
use std::task::{Context, Poll, Waker, ready};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio::time::{Instant, Sleep};

/// Longest request head (request line and headers), bytes: past it, 431.
pub const MAX_HEAD_BYTES: usize = 16 * 1024;
/// Longest request target, bytes: past it, 414.
pub const MAX_TARGET_BYTES: usize = 8 * 1024;
/// Most headers in a head: past it, 431.
const MAX_HEADERS: usize = 64;

/// The deadlines and the body limit one connection keeps.
#[derive(Debug, Clone, Copy)]
pub struct ConnLimits {
    pub head: Duration,
    pub body: Duration,
    pub write: Duration,
    pub max_body: u64,
}

/// Why a head is refused: the answer the client gets before the connection closes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
}

impl Refusal {
    fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
        }
    }

    fn bad(message: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "bad_request", message)
    }

    /// `what` did not arrive whole within `limit`.
    fn late(what: &str, limit: Duration) -> Self {
        let secs = limit.as_secs();
        Self::new(
            StatusCode::REQUEST_TIMEOUT,
            "timeout",
            format!("{what} did not arrive whole within {secs} s"),
        )
    }

    /// The whole HTTP/1.1 answer, closing the connection.
    fn answer(&self) -> Vec<u8> {
        let body = serde_json::to_vec(&ErrorBody {
            code: self.code.into(),
            message: self.message.clone(),
            problems: vec![],
        })
        .unwrap_or_default();
        let mut out = format!(
            "HTTP/1.1 {} {}\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\
             x-content-type-options: nosniff\r\nconnection: close\r\n\r\n",
            self.status.as_u16(),
            self.status.canonical_reason().unwrap_or(""),
            body.len()
        )
        .into_bytes();
        out.extend_from_slice(&body);
        out
    }
}

/// Checks one complete request head (through its blank line) and returns the
/// length of the body that follows it.
pub fn check_head(head: &[u8], max_body: u64) -> Result<u64, Refusal> {
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut req = httparse::Request::new(&mut headers);
    match req.parse(head) {
        Ok(httparse::Status::Complete(_)) => {}
        Ok(httparse::Status::Partial) => return Err(Refusal::bad("the request head is cut short")),
        Err(httparse::Error::TooManyHeaders) => {
            return Err(Refusal::new(
                StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
                "headers_too_large",
                format!("a request has at most {MAX_HEADERS} headers"),
            ));
        }
        Err(httparse::Error::Version) => {
            return Err(Refusal::new(
                StatusCode::HTTP_VERSION_NOT_SUPPORTED,
                "http_version",
                "this server speaks HTTP/1.0 and HTTP/1.1",
            ));
        }
        Err(e) => return Err(Refusal::bad(format!("the request head is malformed ({e})"))),
    }
    let target = req.path.unwrap_or("");
    if target.len() > MAX_TARGET_BYTES {
        return Err(Refusal::new(
            StatusCode::URI_TOO_LONG,
            "uri_too_long",
            format!("a request target is at most {MAX_TARGET_BYTES} bytes"),
        ));
    }
    if !target.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(Refusal::bad(
            "the request target holds bytes that are not printable ASCII (percent-encode them)",
        ));
    }
    let (mut length, mut hosts) = (None, 0);
    for h in req.headers.iter() {
        if h.name.eq_ignore_ascii_case("content-length") {
            if length.is_some() {
                return Err(Refusal::bad("two Content-Length headers"));
            }
            let v = std::str::from_utf8(h.value).unwrap_or("").trim();
            if v.is_empty() || v.len() > 19 || !v.bytes().all(|b| b.is_ascii_digit()) {
                return Err(Refusal::bad("Content-Length is not a number of bytes"));
            }
            length = v.parse::<u64>().ok();
        } else if h.name.eq_ignore_ascii_case("transfer-encoding") {
            let chunked = std::str::from_utf8(h.value)
                .is_ok_and(|v| v.trim().eq_ignore_ascii_case("chunked"));
            return Err(if chunked {
                Refusal::new(
                    StatusCode::LENGTH_REQUIRED,
                    "length_required",
                    "send the body with a Content-Length, not chunked",
                )
            } else {
                Refusal::new(
                    StatusCode::NOT_IMPLEMENTED,
                    "unknown_transfer_coding",
                    "the only body framing served is Content-Length",
                )
            });
        } else if h.name.eq_ignore_ascii_case("host") {
            hosts += 1;
        }
    }
    if hosts > 1 {
        return Err(Refusal::bad("two Host headers"));
    }
    if hosts == 0 && req.version == Some(1) {
        return Err(Refusal::bad("an HTTP/1.1 request needs a Host header"));
    }
    let length = length.unwrap_or(0);
    if length > max_body {
        return Err(Refusal::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "payload_too_large",
            format!("the body is {length} bytes, over the limit of {max_body}"),
        ));
    }
    Ok(length)
}

/// Where the connection is in its stream of requests.
#[derive(Debug)]
enum Phase {
    /// Reading a head; `buf` holds what came so far.
    Head,
    /// Handing hyper a checked head (`head` bytes of `buf`), then `body` more bytes.
    Pass {
        head: usize,
        body: u64,
    },
    /// Writing a refusal, then closed.
    Refusing {
        answer: Vec<u8>,
        at: usize,
    },
    Closed,
}

/// A TCP stream that checks what hyper reads and bounds what it writes.
#[derive(Debug)]
pub struct Guarded {
    io: TcpStream,
    limits: ConnLimits,
    phase: Phase,
    /// Bytes read from the socket and not yet handed to hyper.
    buf: Vec<u8>,
    /// The deadline of the head or body being read (`None`: none running).
    deadline: Option<Pin<Box<Sleep>>>,
    /// Set while a write is stuck: when it fails.
    write_stall: Option<Pin<Box<Sleep>>>,
    /// A head was handed on and its answer not yet flushed: no head
    /// deadline runs (the request is being worked on, not idle), and a bad
    /// pipelined head waits for that answer.
    answering: bool,
    wrote: bool,
    reader: Option<Waker>,
}

impl Guarded {
    pub fn new(io: TcpStream, limits: ConnLimits) -> Self {
        let mut g = Self {
            io,
            limits,
            phase: Phase::Head,
            buf: Vec::new(),
            deadline: None,
            write_stall: None,
            answering: false,
            wrote: false,
            reader: None,
        };
        g.arm(limits.head);
        g
    }

    fn arm(&mut self, after: Duration) {
        self.deadline = Some(Box::pin(tokio::time::sleep_until(Instant::now() + after)));
    }

    fn refuse(&mut self, r: &Refusal) {
        tracing::info!(
            status = r.status.as_u16(),
            code = r.code,
            message = %r.message,
            "refused a request head"
        );
        self.phase = Phase::Refusing {
            answer: r.answer(),
            at: 0,
        };
        self.arm(self.limits.write);
    }

    /// Whether the running deadline has passed (registering the waker if not).
    fn expired(&mut self, cx: &mut Context<'_>) -> bool {
        self.deadline
            .as_mut()
            .is_some_and(|d| d.as_mut().poll(cx).is_ready())
    }

    /// Reads more from the socket into `buf`: `Ok(false)` at end of stream.
    fn fill(&mut self, cx: &mut Context<'_>) -> Poll<io::Result<bool>> {
        let mut chunk = [0u8; 8192];
        let mut rb = ReadBuf::new(&mut chunk);
        ready!(Pin::new(&mut self.io).poll_read(cx, &mut rb))?;
        self.buf.extend_from_slice(rb.filled());
        Poll::Ready(Ok(!rb.filled().is_empty()))
    }

    /// A write to the socket, failing once it has made no progress for the write deadline.
    fn stalled<T>(&mut self, cx: &mut Context<'_>, p: Poll<io::Result<T>>) -> Poll<io::Result<T>> {
        match p {
            Poll::Ready(r) => {
                self.write_stall = None;
                Poll::Ready(r)
            }
            Poll::Pending => {
                let limit = self.limits.write;
                let stall = self
                    .write_stall
                    .get_or_insert_with(|| Box::pin(tokio::time::sleep(limit)));
                if stall.as_mut().poll(cx).is_ready() {
                    tracing::info!(?limit, "closing a connection whose client does not read");
                    self.phase = Phase::Closed;
                    return Poll::Ready(Err(io::Error::new(
                        io::ErrorKind::TimedOut,
                        "the client read nothing within the write deadline",
                    )));
                }
                Poll::Pending
            }
        }
    }
}

impl AsyncRead for Guarded {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        out: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        loop {
            match &mut this.phase {
                Phase::Closed => return Poll::Ready(Ok(())),
                Phase::Refusing { answer, at } => {
                    if *at < answer.len() {
                        match Pin::new(&mut this.io).poll_write(cx, &answer[*at..]) {
                            Poll::Ready(Ok(n)) if n > 0 => {
                                *at += n;
                                continue;
                            }
                            Poll::Pending => {
                                let late = this
                                    .deadline
                                    .as_mut()
                                    .is_some_and(|d| d.as_mut().poll(cx).is_ready());
                                if !late {
                                    return Poll::Pending;
                                }
                            }
                            // A write error or a closed socket: nothing more to say.
                            _ => {}
                        }
                    }
                    let _ = Pin::new(&mut this.io).poll_shutdown(cx);
                    this.phase = Phase::Closed;
                }
                Phase::Pass { head, body } => {
                    if *head > 0 || (*body > 0 && !this.buf.is_empty()) {
                        let take = if *head > 0 {
                            (*head).min(out.remaining())
                        } else {
                            (this.buf.len() as u64)
                                .min(*body)
                                .min(out.remaining() as u64) as usize
                        };
                        out.put_slice(&this.buf[..take]);
                        this.buf.drain(..take);
                        if *head > 0 {
                            *head -= take;
                        } else {
                            *body -= take as u64;
                        }
                        return Poll::Ready(Ok(()));
                    }
                    if *body == 0 {
                        this.phase = Phase::Head;
                        if this.answering {
                            this.deadline = None;
                        } else {
                            this.arm(this.limits.head);
                        }
                        continue;
                    }
                    let late = this
                        .deadline
                        .as_mut()
                        .is_some_and(|d| d.as_mut().poll(cx).is_ready());
                    if late {
                        this.refuse(&Refusal::late("the body", this.limits.body));
                        continue;
                    }
                    // The body goes straight into hyper's buffer, copied once.
                    let room = (out.remaining() as u64).min(*body) as usize;
                    let mut direct = ReadBuf::new(out.initialize_unfilled_to(room));
                    ready!(Pin::new(&mut this.io).poll_read(cx, &mut direct))?;
                    let n = direct.filled().len();
                    if n == 0 {
                        // The client closed mid-body: hyper sees the stream end.
                        this.phase = Phase::Closed;
                        continue;
                    }
                    *body -= n as u64;
                    out.advance(n);
                    return Poll::Ready(Ok(()));
                }
                Phase::Head => {
                    if let Some(end) = find_head_end(&this.buf) {
                        if this.answering {
                            // A pipelined head: checked once the answer before it is out.
                            this.reader = Some(cx.waker().clone());
                            return Poll::Pending;
                        }
                        match check_head(&this.buf[..end], this.limits.max_body) {
                            Ok(body) => {
                                this.phase = Phase::Pass { head: end, body };
                                this.answering = true;
                                this.wrote = false;
                                if body > 0 {
                                    this.arm(this.limits.body);
                                } else {
                                    this.deadline = None;
                                }
                            }
                            Err(r) => this.refuse(&r),
                        }
                        continue;
                    }
                    if this.buf.len() > MAX_HEAD_BYTES {
                        this.refuse(&Refusal::new(
                            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
                            "headers_too_large",
                            format!("a request head is at most {MAX_HEAD_BYTES} bytes"),
                        ));
                        continue;
                    }
                    if this.expired(cx) {
                        if this.buf.is_empty() {
                            // Idle past the head deadline: closed without a word.
                            this.phase = Phase::Closed;
                        } else {
                            this.refuse(&Refusal::late("the request head", this.limits.head));
                        }
                        continue;
                    }
                    if !ready!(this.fill(cx))? {
                        this.phase = Phase::Closed;
                    }
                }
            }
        }
    }
}

/// One past the blank line that ends a head, if `buf` holds one.
fn find_head_end(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == b"\r\n\r\n").map(|i| i + 4)
}

impl AsyncWrite for Guarded {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if matches!(this.phase, Phase::Closed | Phase::Refusing { .. }) {
            return Poll::Ready(Err(io::ErrorKind::BrokenPipe.into()));
        }
        let p = Pin::new(&mut this.io).poll_write(cx, buf);
        // An interim `100 Continue` is not the answer: the body is still to come.
        if matches!(p, Poll::Ready(Ok(n)) if n > 0) && !buf.starts_with(b"HTTP/1.1 1") {
            this.wrote = true;
        }
        this.stalled(cx, p)
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let p = Pin::new(&mut this.io).poll_flush(cx);
        let p = this.stalled(cx, p);
        if matches!(p, Poll::Ready(Ok(()))) && this.wrote && this.answering {
            // The answer is out: from now on the connection is idle.
            this.answering = false;
            if matches!(this.phase, Phase::Head) {
                let head = this.limits.head;
                this.arm(head);
            }
            if let Some(w) = this.reader.take() {
                w.wake();
            }
        }
        p
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().io).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn status(head: impl AsRef<[u8]>) -> u16 {
        match check_head(head.as_ref(), 100) {
            Ok(_) => 200,
            Err(r) => r.status.as_u16(),
        }
    }

    #[test]
    fn heads_hyper_would_refuse_bare_get_a_status_of_their_own() {
        let ok = "GET / HTTP/1.1\r\nHost: a\r\n\r\n";
        assert_eq!(check_head(ok.as_bytes(), 100), Ok(0));
        assert_eq!(
            check_head(
                b"POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 7\r\n\r\n",
                100
            ),
            Ok(7)
        );
        let cases: [(&[u8], u16); 10] = [
            (b"GET /\xff HTTP/1.1\r\nHost: a\r\n\r\n", 400),
            (
                b"POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 1\r\ncontent-length: 1\r\n\r\n",
                400,
            ),
            (
                b"POST / HTTP/1.1\r\nHost: a\r\nContent-Length: -1\r\n\r\n",
                400,
            ),
            (
                b"POST / HTTP/1.1\r\nHost: a\r\nTransfer-Encoding: gzip\r\n\r\n",
                501,
            ),
            (
                b"POST / HTTP/1.1\r\nHost: a\r\nTransfer-Encoding: chunked\r\n\r\n",
                411,
            ),
            (b"GET / HTTP/2.0\r\nHost: a\r\n\r\n", 505),
            (b"GET / HTTP/1.1\r\nHost: a\r\nHost: b\r\n\r\n", 400),
            (b"GET / HTTP/1.1\r\n\r\n", 400),
            (
                b"POST / HTTP/1.1\r\nHost: a\r\nContent-Length: 101\r\n\r\n",
                413,
            ),
            (b"GET / HTTP/1.1\r\nHost: a\r\nno colon here\r\n\r\n", 400),
        ];
        for (head, want) in cases {
            assert_eq!(status(head), want, "{:?}", String::from_utf8_lossy(head));
        }
        let long = format!(
            "GET /{} HTTP/1.1\r\nHost: a\r\n\r\n",
            "a".repeat(MAX_TARGET_BYTES)
        );
        assert_eq!(status(long), 414);
        let many: String = (0..=MAX_HEADERS).map(|i| format!("x-{i}: 1\r\n")).collect();
        assert_eq!(
            status(format!("GET / HTTP/1.1\r\nHost: a\r\n{many}\r\n")),
            431
        );
        // HTTP/1.0 needs no Host.
        assert_eq!(status("GET / HTTP/1.0\r\n\r\n"), 200);
    }

    #[test]
    fn a_refusal_is_a_closing_json_answer() {
        let r = Refusal::bad("two Host headers").answer();
        let text = String::from_utf8(r).expect("text");
        assert!(text.starts_with("HTTP/1.1 400 Bad Request\r\n"), "{text}");
        let body = text.split("\r\n\r\n").nth(1).expect("a body");
        let v: serde_json::Value = serde_json::from_str(body).expect("JSON");
        assert_eq!(v["code"], "bad_request");
        assert!(text.contains(&format!("content-length: {}\r\n", body.len())));
        assert!(text.contains("connection: close"));
    }
}
