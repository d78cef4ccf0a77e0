//! What every request passes on its way in and out: the `Host` check (a
//! loopback server must not answer a page that rebinds a name to it), the
//! headers that keep a browser from sniffing or framing the answers, a
//! request id, and a log line for every error.

use super::app::Explorer;
use super::error::{ApiError, ErrorBody};
use axum::extract::{Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// The page loads only its own script, styles and pictures (score maps
/// arrive as `data:` URLs) and may not be framed.
const CSP: &str = "default-src 'self'; img-src 'self' data:; style-src 'self'; \
                   script-src 'self'; connect-src 'self'; frame-ancestors 'none'";

pub async fn guard(State(explorer): State<Arc<Explorer>>, req: Request, next: Next) -> Response {
    let id = NEXT_ID.fetch_add(1, Ordering::Relaxed);
    let method = req.method().clone();
    let path = req.uri().path().to_owned();
    let mut res = match host_refused(&explorer.hosts, &req) {
        Some(e) => e.into_response(),
        None => next.run(req).await,
    };
    let status = res.status();
    if status.is_client_error() || status.is_server_error() {
        let (code, message) = res
            .extensions()
            .get::<ErrorBody>()
            .map_or(("", ""), |b| (b.code.as_str(), b.message.as_str()));
        let status = status.as_u16();
        match res.status() {
            StatusCode::SERVICE_UNAVAILABLE | StatusCode::INSUFFICIENT_STORAGE => {
                tracing::warn!(id, %method, path, status, code, message, "refused")
            }
            s if s.is_server_error() => {
                tracing::error!(id, %method, path, status, code, message, "failed")
            }
            _ => tracing::info!(id, %method, path, status, code, message, "rejected"),
        }
    }
    let h = res.headers_mut();
    h.insert("x-request-id", HeaderValue::from(id));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    res
}

/// A 421 when `hosts` is not empty and the request's `Host` (its URI's
/// authority under HTTP/2) is not among them, with or without its port.
fn host_refused(hosts: &[String], req: &Request) -> Option<ApiError> {
    if hosts.is_empty() {
        return None;
    }
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .or_else(|| req.uri().authority().map(|a| a.as_str()))
        .unwrap_or("")
        .to_ascii_lowercase();
    let name = match host.rsplit_once(':') {
        Some((name, port)) if !name.is_empty() && port.bytes().all(|b| b.is_ascii_digit()) => name,
        _ => host.as_str(),
    };
    if hosts.iter().any(|h| *h == host || *h == name) {
        return None;
    }
    Some(ApiError::new(
        StatusCode::MISDIRECTED_REQUEST,
        "unknown_host",
        format!(
            "this server answers as {} (`sap serve --allow-host NAME` adds one), not `{host}`",
            hosts.join(", ")
        ),
    ))
}

/// The names a server bound to `addr` answers as, on any port: for loopback,
/// its own names; for a wildcard address, any (unless `extra` names some);
/// else the address itself. `extra` (`--allow-host`) adds names.
pub fn allowed_hosts(addr: std::net::SocketAddr, extra: &[String]) -> Vec<String> {
    let ip = addr.ip();
    if ip.is_unspecified() && extra.is_empty() {
        return vec![];
    }
    let mut names = vec![match ip {
        std::net::IpAddr::V6(v6) => format!("[{v6}]"),
        v4 => v4.to_string(),
    }];
    if ip.is_loopback() {
        names.extend(["localhost", "127.0.0.1", "[::1]"].map(String::from));
    }
    names.extend(extra.iter().cloned());
    names.dedup();
    names
}
