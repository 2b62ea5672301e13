//! The viewer's port: a small TCP front that lets every Foxglove client in, whatever name it gives
//! the protocol.
//!
//! Clients offer the WebSocket subprotocol under two generations of names: `foxglove.websocket.v1`
//! (the ws-protocol spec: `@foxglove/ws-protocol`'s `FoxgloveClient`, older Foxglove releases,
//! Lichtblick before late 2025) and the SDK's `foxglove.sdk.v1` / `foxglove.sdk.v1.1`. The
//! `foxglove` crate 0.30 accepts only the SDK's names and has no setting for others, so the front
//! reads each connection's HTTP upgrade request and, when the client offers the old name and no SDK
//! name, asks the crate's server (on a loopback port of its own) for `foxglove.sdk.v1`, the same
//! messages, then names the protocol back as the client offered it. Every other request passes
//! unchanged (the crate picks among the SDK names, or refuses with 400). After the handshake the
//! bytes are relayed as they are.

use std::io;
use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::oneshot;
use tokio::task::JoinSet;
use tracing::debug;

/// The name of the ws-protocol spec (`@foxglove/ws-protocol`, older Foxglove, Lichtblick).
pub const LEGACY_SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// The names the `foxglove` crate's server accepts (it prefers the newest).
pub const SDK_SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.sdk.v1.1"];
/// What the front asks the server for in place of the legacy name: the same messages.
const LEGACY_AS: &str = "foxglove.sdk.v1";
/// Longest HTTP head read (a browser's upgrade request is well under 2 KiB).
const MAX_HEAD: usize = 16 * 1024;
const HEADER: &str = "sec-websocket-protocol";

/// The names a request or response head offers in its `Sec-WebSocket-Protocol` headers.
pub fn offered(head: &str) -> Vec<String> {
    head.split("\r\n")
        .filter_map(|line| line.split_once(':'))
        .filter(|(name, _)| name.trim().eq_ignore_ascii_case(HEADER))
        .flat_map(|(_, value)| value.split(',').map(|v| v.trim().to_string()))
        .filter(|v| !v.is_empty())
        .collect()
}

/// The request head to send the server, and whether the legacy name was replaced: only when the
/// client offers `foxglove.websocket.v1` and none of the SDK's names.
pub fn rewrite_request(head: &str) -> (String, bool) {
    let names = offered(head);
    let legacy_only = names.iter().any(|n| n == LEGACY_SUBPROTOCOL) && !names.iter().any(|n| SDK_SUBPROTOCOLS.contains(&n.as_str()));
    if !legacy_only {
        return (head.to_string(), false);
    }
    (replace_header(head, LEGACY_AS), true)
}

/// The server's response head as the client expects it: the protocol named as the client offered.
pub fn rewrite_response(head: &str) -> String {
    if offered(head).iter().any(|n| n == LEGACY_AS) { replace_header(head, LEGACY_SUBPROTOCOL) } else { head.to_string() }
}

/// `head` with every `Sec-WebSocket-Protocol` header replaced by one naming `value`.
fn replace_header(head: &str, value: &str) -> String {
    let mut done = false;
    let lines: Vec<String> = head
        .split("\r\n")
        .filter_map(|line| match line.split_once(':') {
            Some((name, _)) if name.trim().eq_ignore_ascii_case(HEADER) => {
                (!std::mem::replace(&mut done, true)).then(|| format!("Sec-WebSocket-Protocol: {value}"))
            }
            _ => Some(line.to_string()),
        })
        .collect();
    lines.join("\r\n")
}

/// Accept connections on `listener` and relay each to the server at `backend` until `stop`; then
/// close the port and let the open relays pass on the server's close (the server has stopped, so
/// each ends when its client has closed too), for at most [`LINGER`].
pub async fn serve(listener: TcpListener, backend: SocketAddr, mut stop: oneshot::Receiver<()>) {
    let mut relays = JoinSet::new();
    loop {
        tokio::select! {
            _ = &mut stop => break,
            accepted = listener.accept() => match accepted {
                Ok((client, peer)) => {
                    relays.spawn(async move {
                        if let Err(e) = relay(client, backend).await {
                            debug!("viewer client {peer}: {e}");
                        }
                    });
                }
                // Out of descriptors or similar: refuse this one, keep serving.
                Err(e) => debug!("viewer: accept failed: {e}"),
            },
            // Reap finished relays as they end.
            Some(_) = relays.join_next(), if !relays.is_empty() => {}
        }
    }
    drop(listener);
    let _ = tokio::time::timeout(LINGER, async { while relays.join_next().await.is_some() {} }).await;
}

/// How long a stopping viewer waits for its clients to close after the server's close frame (a
/// client that never does is then cut off).
pub const LINGER: Duration = Duration::from_secs(1);

/// One connection: the upgrade request (rewritten), the response (rewritten back), then the bytes.
async fn relay(mut client: TcpStream, backend: SocketAddr) -> io::Result<()> {
    let _ = client.set_nodelay(true);
    let (head, rest) = read_head(&mut client).await?;
    let (head, renamed) = rewrite_request(&head);
    let mut server = TcpStream::connect(backend).await?;
    let _ = server.set_nodelay(true);
    server.write_all(head.as_bytes()).await?;
    server.write_all(&rest).await?;
    let (head, rest) = read_head(&mut server).await?;
    let head = if renamed { rewrite_response(&head) } else { head };
    client.write_all(head.as_bytes()).await?;
    client.write_all(&rest).await?;
    tokio::io::copy_bidirectional(&mut client, &mut server).await?;
    Ok(())
}

/// An HTTP head up to and including its blank line, and whatever was read after it.
async fn read_head(stream: &mut TcpStream) -> io::Result<(String, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(end + 4);
            let head = String::from_utf8(buf).map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "HTTP head is not UTF-8"))?;
            return Ok((head, rest));
        }
        if buf.len() > MAX_HEAD {
            return Err(io::Error::new(io::ErrorKind::InvalidData, "HTTP head too long"));
        }
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Err(io::Error::new(io::ErrorKind::UnexpectedEof, "closed before the end of the HTTP head"));
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(protocols: &[&str]) -> String {
        let mut head = String::from("GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n");
        for p in protocols {
            head.push_str(&format!("sec-websocket-protocol: {p}\r\n"));
        }
        head + "Sec-WebSocket-Version: 13\r\n\r\n"
    }

    #[test]
    fn only_a_client_offering_the_old_name_alone_is_renamed() {
        let (head, renamed) = rewrite_request(&request(&["foxglove.websocket.v1"]));
        assert!(renamed);
        assert_eq!(offered(&head), ["foxglove.sdk.v1"]);
        assert!(head.ends_with("Sec-WebSocket-Version: 13\r\n\r\n") && head.contains("Upgrade: websocket\r\n"), "{head:?}");
        // Split over two headers, or listed with others, it is still found.
        let (head, renamed) = rewrite_request(&request(&["x.other", "foxglove.websocket.v1"]));
        assert!(renamed && offered(&head) == ["foxglove.sdk.v1"], "{head:?}");
        for protocols in [
            &["foxglove.sdk.v1"][..],
            &["foxglove.sdk.v1.1, foxglove.sdk.v1"],
            &["foxglove.websocket.v1, foxglove.sdk.v1"],
            &["foxglove.websocket.v2"],
            &[],
        ] {
            let original = request(protocols);
            assert_eq!(rewrite_request(&original), (original.clone(), false), "{protocols:?}");
        }
    }

    #[test]
    fn the_answer_names_the_protocol_as_the_client_did() {
        let response = "HTTP/1.1 101 Switching Protocols\r\nconnection: Upgrade\r\nupgrade: websocket\r\nsec-websocket-protocol: foxglove.sdk.v1\r\nsec-websocket-accept: abc=\r\n\r\n";
        let back = rewrite_response(response);
        assert_eq!(offered(&back), ["foxglove.websocket.v1"]);
        assert_eq!(back.replace("Sec-WebSocket-Protocol: foxglove.websocket.v1", "sec-websocket-protocol: foxglove.sdk.v1"), response);
        let refused = "HTTP/1.1 400 Bad Request\r\ncontent-length: 46\r\n\r\n";
        assert_eq!(rewrite_response(refused), refused);
    }
}
