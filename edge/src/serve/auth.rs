//! Who may call: without a token the server listens on loopback only; with
//! one, every call (reflection included) must carry the metadata
//! `authorization: Bearer TOKEN`.

use std::net::SocketAddr;
use tonic::{Request, Status};

/// Why an address may not be listened on.
#[derive(Debug, thiserror::Error)]
#[error("{0} is not a loopback address: without --token the edge listens on loopback only (127.0.0.1 or ::1); give --token T to listen on the network")]
pub struct NotLoopback(pub SocketAddr);

/// Refuses a non-loopback `listen` unless a token guards the server.
pub fn check_listen(listen: SocketAddr, token: Option<&str>) -> Result<(), NotLoopback> {
    if token.is_none() && !listen.ip().is_loopback() {
        return Err(NotLoopback(listen));
    }
    Ok(())
}

/// An interceptor admitting calls with `authorization: Bearer token` (every
/// call when `token` is `None`).
pub fn bearer(token: Option<String>) -> impl FnMut(Request<()>) -> Result<Request<()>, Status> + Clone {
    let expected = token.map(|t| format!("Bearer {t}"));
    move |request: Request<()>| {
        let Some(expected) = &expected else {
            return Ok(request);
        };
        match request.metadata().get("authorization").map(|v| v.as_bytes()) {
            Some(given) if constant_time_eq(given, expected.as_bytes()) => Ok(request),
            Some(_) => Err(Status::unauthenticated("wrong token")),
            None => Err(Status::unauthenticated(
                "this edge needs `authorization: Bearer TOKEN`",
            )),
        }
    }
}

/// Compares without stopping at the first difference, so the time taken
/// does not tell how much of a guess was right.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_without_a_token() {
        let lan: SocketAddr = "192.168.1.5:50051".parse().unwrap();
        assert!(check_listen(lan, None).is_err());
        assert!(check_listen(lan, Some("t")).is_ok());
        assert!(check_listen("127.0.0.1:0".parse().unwrap(), None).is_ok());
        assert!(check_listen("[::1]:0".parse().unwrap(), None).is_ok());
    }

    #[test]
    fn the_bearer_token_is_checked() {
        let mut check = bearer(Some("s3cret".into()));
        let with = |value: Option<&str>| {
            let mut r = Request::new(());
            if let Some(v) = value {
                r.metadata_mut().insert("authorization", v.parse().unwrap());
            }
            r
        };
        assert!(check(with(Some("Bearer s3cret"))).is_ok());
        for bad in [Some("Bearer s3cres"), Some("s3cret"), None] {
            assert_eq!(check(with(bad)).unwrap_err().code(), tonic::Code::Unauthenticated);
        }
        assert!(bearer(None)(with(None)).is_ok());
    }
}
