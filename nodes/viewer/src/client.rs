//! A minimal blocking client of the Foxglove WebSocket protocol (`foxglove.sdk.v1` unless told otherwise): connect, read
//! the advertised channels, subscribe, read MessageData frames. For the viewer's tests and the
//! `furuta bench viewer` load, not for users (they have Foxglove).

use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::{Message as WsMessage, WebSocket};

/// The subprotocol the viewer speaks.
pub const SUBPROTOCOL: &str = "foxglove.sdk.v1";

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("connect to ws://{addr}: {reason}")]
    Connect { addr: SocketAddr, reason: String },
    #[error("websocket: {0}")]
    Ws(#[from] tungstenite::Error),
    #[error("protocol: {0}")]
    Protocol(String),
    #[error("the server closed the connection")]
    Closed,
    #[error("timed out waiting for {0}")]
    Timeout(&'static str),
}

/// One advertised channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub id: u64,
    pub topic: String,
    pub encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema: String,
}

/// One MessageData frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub subscription: u32,
    pub log_time: u64,
    pub payload: Vec<u8>,
}

#[derive(Debug)]
pub struct Client {
    ws: WebSocket<TcpStream>,
    channels: Vec<Channel>,
}

impl Client {
    /// Connect (retrying until `timeout` while the server is not up yet), offering `foxglove.sdk.v1`.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, ClientError> {
        let (client, chosen) = Self::connect_offering(addr, timeout, &[SUBPROTOCOL])?;
        if chosen != SUBPROTOCOL {
            return Err(ClientError::Protocol(format!("server chose subprotocol `{chosen}`")));
        }
        Ok(client)
    }

    /// Connect offering `subprotocols` (one header, comma-separated, as browsers send them); the
    /// client and the subprotocol the server chose.
    pub fn connect_offering(addr: SocketAddr, timeout: Duration, subprotocols: &[&str]) -> Result<(Self, String), ClientError> {
        let deadline = Instant::now() + timeout;
        let stream = loop {
            match TcpStream::connect_timeout(&addr, Duration::from_secs(1)) {
                Ok(s) => break s,
                Err(e) if Instant::now() > deadline => return Err(ClientError::Connect { addr, reason: e.to_string() }),
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        };
        let _ = stream.set_nodelay(true);
        let mut request = format!("ws://{addr}/").into_client_request()?;
        let offered = HeaderValue::from_str(&subprotocols.join(", ")).map_err(|e| ClientError::Protocol(e.to_string()))?;
        request.headers_mut().insert("Sec-WebSocket-Protocol", offered);
        let (ws, response) =
            tungstenite::client::client(request, stream).map_err(|e| ClientError::Connect { addr, reason: e.to_string() })?;
        let chosen = response.headers().get("Sec-WebSocket-Protocol").and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
        Ok((Self { ws, channels: Vec::new() }, chosen))
    }

    /// The channels advertised so far.
    pub fn channels(&self) -> &[Channel] {
        &self.channels
    }

    /// Read until `topic` is advertised; its channel.
    pub fn wait_for_channel(&mut self, topic: &str, timeout: Duration) -> Result<Channel, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(c) = self.channels.iter().find(|c| c.topic == topic) {
                return Ok(c.clone());
            }
            if self.read(deadline)?.is_none() {
                return Err(ClientError::Timeout("the advertisement"));
            }
        }
    }

    /// Subscribe: (subscription id, channel id) pairs.
    pub fn subscribe(&mut self, subscriptions: &[(u32, u64)]) -> Result<(), ClientError> {
        let list: Vec<serde_json::Value> =
            subscriptions.iter().map(|(id, channel)| serde_json::json!({"id": id, "channelId": channel})).collect();
        let text = serde_json::json!({"op": "subscribe", "subscriptions": list}).to_string();
        self.ws.send(WsMessage::text(text))?;
        Ok(())
    }

    /// The next MessageData frame (advertisements and other text frames are taken in on the way);
    /// None after `timeout` without one.
    pub fn next_frame(&mut self, timeout: Duration) -> Result<Option<Frame>, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.read(deadline)? {
                None => return Ok(None),
                Some(Some(frame)) => return Ok(Some(frame)),
                Some(None) => {}
            }
        }
    }

    /// One WebSocket message: Some(Some(frame)) for MessageData, Some(None) for anything else, None
    /// at the deadline.
    fn read(&mut self, deadline: Instant) -> Result<Option<Option<Frame>>, ClientError> {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        self.ws.get_ref().set_read_timeout(Some(left)).map_err(|e| ClientError::Protocol(e.to_string()))?;
        let message = match self.ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e)) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return Ok(None);
            }
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => return Err(ClientError::Closed),
            Err(e) => return Err(e.into()),
        };
        match message {
            WsMessage::Binary(bytes) => {
                if bytes.len() < 13 || bytes[0] != 0x01 {
                    return Ok(Some(None));
                }
                let subscription = u32::from_le_bytes(bytes[1..5].try_into().expect("4 bytes"));
                let log_time = u64::from_le_bytes(bytes[5..13].try_into().expect("8 bytes"));
                Ok(Some(Some(Frame { subscription, log_time, payload: bytes[13..].to_vec() })))
            }
            WsMessage::Text(text) => {
                let v: serde_json::Value =
                    serde_json::from_str(text.as_str()).map_err(|e| ClientError::Protocol(format!("{e}: {}", text.as_str())))?;
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().into_iter().flatten() {
                        let s = |k: &str| c[k].as_str().unwrap_or_default().to_string();
                        self.channels.push(Channel {
                            id: c["id"].as_u64().unwrap_or_default(),
                            topic: s("topic"),
                            encoding: s("encoding"),
                            schema_name: s("schemaName"),
                            schema_encoding: s("schemaEncoding"),
                            schema: s("schema"),
                        });
                    }
                }
                Ok(Some(None))
            }
            _ => Ok(Some(None)),
        }
    }
}
