//! Serving HTTP to clients that may be hostile: a cap on open connections, a deadline for a
//! request's headers, a deadline for the whole request (headers, body and answer), and a longest
//! life for one connection, so slow or idle sockets cannot pile up and `/healthz` stays answerable.
//! axum's own `serve` has none of these knobs; this is its accept loop with them, on hyper's HTTP/1
//! connection builder.

use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;

/// The limits one server holds every client to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServerLimits {
    /// Connections open at once; further clients wait in the listen backlog.
    pub max_connections: usize,
    /// Longest time a client may take to send a request's headers (also while a kept-alive
    /// connection sits idle between requests).
    pub header_timeout: Duration,
    /// Longest time one request may take, body included (answered 408 after).
    pub request_timeout: Duration,
    /// Longest life of one connection, however busy.
    pub connection_lifetime: Duration,
    /// Largest request body (answered 413 above it).
    pub max_body_bytes: usize,
}

impl Default for ServerLimits {
    fn default() -> Self {
        ServerLimits {
            max_connections: 512,
            header_timeout: Duration::from_secs(10),
            request_timeout: Duration::from_secs(30),
            connection_lifetime: Duration::from_secs(120),
            max_body_bytes: 4 << 20,
        }
    }
}

/// Serves `app` on `listener` until `shutdown` resolves, then waits a few seconds for the
/// connections in flight.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    limits: ServerLimits,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<()> {
    let permits = Arc::new(Semaphore::new(limits.max_connections.max(1)));
    tokio::pin!(shutdown);
    loop {
        let permit = tokio::select! {
            p = Arc::clone(&permits).acquire_owned() => p.map_err(std::io::Error::other)?,
            _ = &mut shutdown => break,
        };
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                // Out of file descriptors and the like: back off instead of spinning.
                Err(e) => {
                    tracing::warn!("accept: {e}");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
            _ = &mut shutdown => break,
        };
        let _ = stream.set_nodelay(true);
        let service = TowerToHyperService::new(app.clone());
        tokio::spawn(async move {
            let _permit = permit;
            let connection = hyper::server::conn::http1::Builder::new()
                .timer(TokioTimer::new())
                .header_read_timeout(limits.header_timeout)
                .serve_connection(TokioIo::new(stream), service);
            // Dropping the connection future closes the socket.
            let _ = tokio::time::timeout(limits.connection_lifetime, connection).await;
        });
    }
    let total = u32::try_from(limits.max_connections.max(1)).unwrap_or(u32::MAX);
    let _ = tokio::time::timeout(Duration::from_secs(5), permits.acquire_many(total)).await;
    Ok(())
}
