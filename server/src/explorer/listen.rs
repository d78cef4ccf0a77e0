//! The socket side: HTTP/1.1 connections whose heads, bodies and writes are
//! held to deadlines and whose heads are checked before hyper reads them
//! ([`super::conn`]), a cap on open connections, and a shutdown that stops
//! all work and waits a bounded time for what is in flight.

use super::app::Explorer;
use super::conn::{ConnLimits, Guarded};
use super::routes::router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use std::sync::Arc;
use std::time::Duration;
use tokio::io::AsyncWriteExt as _;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Semaphore;

/// Serves `explorer` on `listener` until SIGTERM or Ctrl-C (or `stop`
/// ends), answering only the `Host` names [`super::guard::allowed_hosts`]
/// gives for the bound address plus `allow_hosts`.
pub async fn serve(
    listener: TcpListener,
    allow_hosts: &[String],
    explorer: Explorer,
    stop: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let bound = listener.local_addr()?;
    let explorer = Arc::new(explorer.with_hosts(super::guard::allowed_hosts(bound, allow_hosts)));
    let url = format!("http://{bound}/");
    println!("SAP Explorer at {url}");
    tracing::info!(%url, "serving");
    let limits = explorer.limits.clone();
    let app = router(explorer.clone());
    let conn = ConnLimits {
        head: Duration::from_secs(limits.header_timeout_secs),
        body: Duration::from_secs(limits.body_timeout_secs),
        write: Duration::from_secs(limits.write_timeout_secs),
        max_body: limits.max_body_bytes as u64,
    };
    let mut http = hyper::server::conn::http1::Builder::new();
    // hyper's own head deadline only backs up the guard's, which answers in JSON.
    http.timer(TokioTimer::new())
        .header_read_timeout(conn.head + Duration::from_secs(1));
    let open = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    let graceful = GracefulShutdown::new();
    let stop = async {
        tokio::select! {
            _ = stop => {},
            _ = signal() => {},
        }
    };
    tokio::pin!(stop);
    loop {
        let (stream, peer) = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok(a) => a,
                Err(err) => {
                    // Out of file descriptors, say: wait for some to close.
                    tracing::warn!(%err, "accept failed");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            () = &mut stop => break,
        };
        let Ok(slot) = open.clone().try_acquire_owned() else {
            tokio::spawn(refuse(stream));
            continue;
        };
        let io = TokioIo::new(Guarded::new(stream, conn));
        let served = http.serve_connection(io, TowerToHyperService::new(app.clone()));
        let served = graceful.watch(served);
        tokio::spawn(async move {
            if let Err(err) = served.await {
                tracing::debug!(%peer, %err, "connection ended");
            }
            drop(slot);
        });
    }
    drop(listener);
    tracing::info!("shutting down: stopping all work");
    explorer.stop_work();
    let drain = Duration::from_secs(limits.drain_secs);
    if tokio::time::timeout(drain, graceful.shutdown())
        .await
        .is_err()
    {
        tracing::warn!(
            ?drain,
            "connections still open after the drain; closing them"
        );
    }
    Ok(())
}

/// A connection past the cap: a JSON 503, then closed.
async fn refuse(mut stream: TcpStream) {
    let body = r#"{"code":"busy","message":"too many open connections; retry shortly"}"#;
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\n\
         content-length: {}\r\nretry-after: 1\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = tokio::time::timeout(Duration::from_secs(1), stream.write_all(answer.as_bytes())).await;
}

/// SIGTERM or Ctrl-C.
async fn signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
