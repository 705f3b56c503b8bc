//! The gRPC client of one edge, with its bearer token on every call.

use clickbait_proto::v1::edge_client;
use std::time::Duration;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};
use tonic::{Request, Status};

/// A connected edge.
pub type EdgeClient = edge_client::EdgeClient<InterceptedService<Channel, Bearer>>;

/// How long a connection attempt may take.
const CONNECT: Duration = Duration::from_secs(3);
/// HTTP/2 pings find an edge that vanished without closing its socket.
const KEEP_ALIVE: Duration = Duration::from_secs(2);
const KEEP_ALIVE_TIMEOUT: Duration = Duration::from_secs(5);

/// Adds `authorization: Bearer T` to every call when the edge has a token.
#[derive(Clone, Debug)]
pub struct Bearer(Option<MetadataValue<Ascii>>);

impl Bearer {
    /// The header for `token`; `None` when the token cannot be a header.
    pub fn new(token: Option<&str>) -> Option<Self> {
        match token {
            None => Some(Self(None)),
            Some(t) => format!("Bearer {t}").parse().ok().map(|v| Self(Some(v))),
        }
    }
}

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(value) = &self.0 {
            request.metadata_mut().insert("authorization", value.clone());
        }
        Ok(request)
    }
}

/// The endpoint of `url` (`http://host:port`); `None` when it is not one.
pub fn endpoint(url: &str) -> Option<Endpoint> {
    if !url.starts_with("http://") {
        return None;
    }
    let endpoint = Endpoint::from_shared(url.to_string()).ok()?;
    endpoint.uri().authority()?;
    Some(
        endpoint
            .connect_timeout(CONNECT)
            .http2_keep_alive_interval(KEEP_ALIVE)
            .keep_alive_timeout(KEEP_ALIVE_TIMEOUT),
    )
}

/// Connects to `endpoint`.
pub async fn connect(endpoint: &Endpoint, bearer: Bearer) -> Result<EdgeClient, tonic::transport::Error> {
    let channel = endpoint.connect().await?;
    Ok(edge_client::EdgeClient::with_interceptor(channel, bearer))
}
