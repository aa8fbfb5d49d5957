//! The live view: the SDK's WebSocket server on a context of the view's
//! channels, serving the URDF's meshes as assets and the controller's clock
//! as the server's time.

use crate::{Assets, ViewError};
use foxglove::websocket::{AnyClient, Capability, ChannelView, Client, ServerListener};
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Counts the clients' live subscriptions (what `priostack` prints, and what
/// tests wait for).
struct Subscriptions(Arc<AtomicUsize>);

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
    fn on_unsubscribe(&self, _client: Client, _channel: ChannelView) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Where `--foxglove` listens without an address: loopback, Foxglove's own
/// default port.
pub const DEFAULT_ADDRESS: (&str, u16) = ("127.0.0.1", 8765);

/// `HOST:PORT`, `HOST` or `:PORT`, the rest from [`DEFAULT_ADDRESS`]. An
/// IPv6 host goes in brackets (`[::1]:8765`).
pub fn parse_address(given: &str) -> Result<(String, u16), ViewError> {
    let err = |why: &str| ViewError::Address {
        given: given.to_owned(),
        why: why.to_owned(),
    };
    let given_t = given.trim();
    if given_t.is_empty() {
        return Ok((DEFAULT_ADDRESS.0.to_owned(), DEFAULT_ADDRESS.1));
    }
    let (host, port) = if let Some(rest) = given_t.strip_prefix('[') {
        let end = rest
            .find(']')
            .ok_or_else(|| err("an IPv6 host needs its closing ]"))?;
        let host = &rest[..end];
        match &rest[end + 1..] {
            "" => (host, None),
            p => (
                host,
                Some(p.strip_prefix(':').ok_or_else(|| err("junk after ]"))?),
            ),
        }
    } else {
        match given_t.rsplit_once(':') {
            Some((h, _)) if h.contains(':') => {
                return Err(err("put an IPv6 host in brackets, [::1]:8765"));
            }
            Some((h, p)) => (h, Some(p)),
            None => (given_t, None),
        }
    };
    let host = if host.is_empty() {
        DEFAULT_ADDRESS.0
    } else {
        host
    };
    let port = match port {
        None => DEFAULT_ADDRESS.1,
        Some(p) => p
            .parse::<u16>()
            .map_err(|_| err("the port is not a number from 0 to 65535"))?,
    };
    Ok((host.to_owned(), port))
}

/// A running live server.
pub struct LiveServer {
    handle: Option<WebSocketServerHandle>,
    port: u16,
    host: String,
    subscriptions: Arc<AtomicUsize>,
}

impl LiveServer {
    /// Start serving `ctx`'s channels on `host:port` (port 0: any free
    /// port, see [`LiveServer::port`]).
    pub fn start(
        ctx: &Arc<Context>,
        host: &str,
        port: u16,
        assets: Option<Assets>,
    ) -> Result<LiveServer, ViewError> {
        let subscriptions = Arc::new(AtomicUsize::new(0));
        let mut server = WebSocketServer::new()
            .context(ctx)
            .listener(Arc::new(Subscriptions(subscriptions.clone())))
            .name(format!("priostack {}", env!("CARGO_PKG_VERSION")))
            .bind(host, port)
            .capabilities([Capability::Time]);
        if let Some(assets) = assets {
            server = server.fetch_asset_handler_blocking_fn(move |_: AnyClient, uri: String| {
                assets.fetch(&uri)
            });
        }
        let handle = server.start_blocking().map_err(|e| ViewError::Server {
            address: format!("{host}:{port}"),
            message: e.to_string(),
        })?;
        Ok(LiveServer {
            port: handle.port(),
            handle: Some(handle),
            host: host.to_owned(),
            subscriptions,
        })
    }

    /// The clients' subscriptions now, readable from any thread.
    pub fn subscriptions(&self) -> Arc<AtomicUsize> {
        self.subscriptions.clone()
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// `ws://HOST:PORT`.
    pub fn url(&self) -> String {
        if self.host.contains(':') {
            format!("ws://[{}]:{}", self.host, self.port)
        } else {
            format!("ws://{}:{}", self.host, self.port)
        }
    }

    /// Tell clients the controller's time (ns): Foxglove's clock follows it.
    pub fn broadcast_time(&self, ns: u64) {
        if let Some(h) = &self.handle {
            h.broadcast_time(ns);
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().wait_blocking();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses() {
        let ok = |s: &str| parse_address(s).unwrap();
        assert_eq!(ok(""), ("127.0.0.1".into(), 8765));
        assert_eq!(ok("0.0.0.0:9000"), ("0.0.0.0".into(), 9000));
        assert_eq!(ok(":9001"), ("127.0.0.1".into(), 9001));
        assert_eq!(ok("localhost"), ("localhost".into(), 8765));
        assert_eq!(ok("[::1]:8766"), ("::1".into(), 8766));
        assert_eq!(ok("[::1]"), ("::1".into(), 8765));
        for bad in ["host:port", "1.2.3.4:70000", "::1", "[::1", "[::1]x"] {
            let e = parse_address(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }
}
