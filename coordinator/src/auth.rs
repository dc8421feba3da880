//! Bearer tokens: one for clients, one for workers, checked by interceptors.
//!
//! No token: `UNAUTHENTICATED`. The other kind's token: `PERMISSION_DENIED` (a worker
//! token cannot submit experiments, a client token cannot take work). Tokens come from
//! an environment variable or a file (see the CLI); comparison is constant-time.

use tonic::{Request, Status};

/// The two tokens a coordinator accepts.
#[derive(Clone, Debug)]
pub struct Tokens {
    pub client: String,
    pub worker: String,
}

/// Which service a call is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Client,
    Worker,
}

fn equal(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Tokens {
    /// Checks the `authorization` header of a call made in `role`.
    pub fn check<T>(&self, role: Role, request: Request<T>) -> Result<Request<T>, Status> {
        let presented = bearer(request.metadata())
            .ok_or_else(|| Status::unauthenticated("missing `authorization: Bearer <token>`"))?;
        let (mine, other) = match role {
            Role::Client => (&self.client, &self.worker),
            Role::Worker => (&self.worker, &self.client),
        };
        if equal(presented.as_bytes(), mine.as_bytes()) {
            Ok(request)
        } else if equal(presented.as_bytes(), other.as_bytes()) {
            Err(Status::permission_denied(match role {
                Role::Client => "a worker token cannot call the experiment service",
                Role::Worker => "a client token cannot call the worker service",
            }))
        } else {
            Err(Status::unauthenticated("unknown token"))
        }
    }
}

/// The bearer token of a call, if it has one.
pub fn bearer(metadata: &tonic::metadata::MetadataMap) -> Option<&str> {
    metadata.get("authorization").and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "))
}

/// Reads a token from a file (trimmed) or an environment variable.
pub fn load_token(file: Option<&std::path::Path>, env: &str) -> anyhow::Result<Option<String>> {
    if let Some(path) = file {
        let t = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read token file {}: {e}", path.display()))?;
        return Ok(Some(t.trim().to_string()));
    }
    Ok(std::env::var(env).ok().map(|t| t.trim().to_string()).filter(|t| !t.is_empty()))
}

/// Adds the bearer token to an outgoing request.
pub fn with_token<T>(mut request: Request<T>, token: &str) -> Request<T> {
    if let Ok(v) = format!("Bearer {token}").parse() {
        request.metadata_mut().insert("authorization", v);
    }
    request
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_are_checked() {
        let t = Tokens { client: "c".into(), worker: "w".into() };
        let req = |tok: Option<&str>| match tok {
            Some(tok) => with_token(Request::new(()), tok),
            None => Request::new(()),
        };
        assert!(t.check(Role::Client, req(Some("c"))).is_ok());
        assert_eq!(t.check(Role::Client, req(None)).unwrap_err().code(), tonic::Code::Unauthenticated);
        assert_eq!(t.check(Role::Client, req(Some("x"))).unwrap_err().code(), tonic::Code::Unauthenticated);
        assert_eq!(t.check(Role::Client, req(Some("w"))).unwrap_err().code(), tonic::Code::PermissionDenied);
        assert_eq!(t.check(Role::Worker, req(Some("c"))).unwrap_err().code(), tonic::Code::PermissionDenied);
        assert!(t.check(Role::Worker, req(Some("w"))).is_ok());
    }
}
