//! Who may read the pages.
//!
//! - **With a token** (always when bound to an address other than loopback; `--token`
//!   otherwise): a request is served only when it carries the token, as the query parameter
//!   `token=` (the link printed at start; the answer then sets an `HttpOnly`,
//!   `SameSite=Strict` cookie so the page's own requests carry it), that cookie
//!   (`ephe_token_<port>`: cookies ignore ports, so two servers on one host keep one each;
//!   any `ephe_token...` cookie holding the token is accepted), or the header
//!   `Authorization: Bearer <token>`. Anything else gets 401.
//! - **Without a token** (the default, bound to 127.0.0.1): a request whose `Host` header is
//!   not a loopback name (`localhost`, `127.0.0.1`, `[::1]`, with any port) gets 403, so a
//!   web page elsewhere cannot read the runs through DNS rebinding.
//!
//! Tokens are compared in constant time.

use axum::http::{HeaderMap, HeaderValue, header};

/// The prefix of the cookie that carries the token after the first request.
pub const COOKIE: &str = "ephe_token";

/// A new random token: 32 hex digits from the operating system's generator.
///
/// # Errors
/// When `/dev/urandom` cannot be read.
pub fn random_token() -> std::io::Result<String> {
    use std::io::Read;
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// Equal strings, in time that depends on their lengths only.
pub fn same(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

/// How a request proved it may read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// By cookie or header, or no token is needed.
    Allowed,
    /// By the query parameter: answer with the cookie set.
    AllowedSetCookie,
    /// No or a wrong token: 401.
    NoToken,
    /// No token is set and the Host is not loopback: 403.
    ForeignHost,
}

/// The token given in a query string (`a=1&token=T`), if any.
fn query_token(query: Option<&str>) -> Option<&str> {
    query?.split('&').find_map(|kv| kv.strip_prefix("token="))
}

/// The values of the `ephe_token...` cookies.
fn cookie_tokens(headers: &HeaderMap) -> impl Iterator<Item = &str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|c| {
            let (name, value) = c.trim().split_once('=')?;
            name.starts_with(COOKIE).then_some(value)
        })
}

fn bearer_token(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)?
        .to_str()
        .ok()?
        .strip_prefix("Bearer ")
}

/// True for a `Host` header naming the loopback interface (any port).
pub fn loopback_host(host: Option<&HeaderValue>) -> bool {
    let Some(host) = host.and_then(|h| h.to_str().ok()) else {
        return false;
    };
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        host.rsplit_once(':').map_or(host, |(n, _)| n)
    };
    matches!(name, "localhost" | "127.0.0.1" | "::1")
}

/// Decides on one request.
pub fn check(token: Option<&str>, query: Option<&str>, headers: &HeaderMap) -> Verdict {
    let Some(token) = token else {
        return if loopback_host(headers.get(header::HOST)) {
            Verdict::Allowed
        } else {
            Verdict::ForeignHost
        };
    };
    let given = |t: Option<&str>| t.is_some_and(|t| same(t, token));
    if cookie_tokens(headers).any(|t| given(Some(t))) || given(bearer_token(headers)) {
        Verdict::Allowed
    } else if given(query_token(query)) {
        Verdict::AllowedSetCookie
    } else {
        Verdict::NoToken
    }
}

/// The `Set-Cookie` value that keeps the token of the server on `port`.
pub fn set_cookie(token: &str, port: u16) -> String {
    format!("{COOKIE}_{port}={token}; Path=/; HttpOnly; SameSite=Strict")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(header::HeaderName, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(k.clone(), HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn the_token_is_required_when_set() {
        let t = Some("abc123");
        let none = headers(&[(header::HOST, "10.0.0.1:8000")]);
        assert_eq!(check(t, None, &none), Verdict::NoToken);
        assert_eq!(check(t, Some("token=abc12"), &none), Verdict::NoToken);
        assert_eq!(check(t, Some("token=abc1234"), &none), Verdict::NoToken);
        assert_eq!(
            check(t, Some("x=1&token=abc123"), &none),
            Verdict::AllowedSetCookie
        );
        let cookie = headers(&[(header::COOKIE, "a=b; ephe_token=abc123")]);
        assert_eq!(check(t, None, &cookie), Verdict::Allowed);
        let two = headers(&[(header::COOKIE, "ephe_token_1=zzz; ephe_token_2=abc123")]);
        assert_eq!(check(t, None, &two), Verdict::Allowed);
        let other = headers(&[(header::COOKIE, "other=abc123")]);
        assert_eq!(check(t, None, &other), Verdict::NoToken);
        let wrong = headers(&[(header::COOKIE, "ephe_token=zzz")]);
        assert_eq!(check(t, None, &wrong), Verdict::NoToken);
        let bearer = headers(&[(header::AUTHORIZATION, "Bearer abc123")]);
        assert_eq!(check(t, None, &bearer), Verdict::Allowed);
    }

    #[test]
    fn without_a_token_only_loopback_hosts_are_served() {
        for host in ["127.0.0.1:8000", "localhost:1", "[::1]:80", "localhost"] {
            let h = headers(&[(header::HOST, host)]);
            assert_eq!(check(None, None, &h), Verdict::Allowed, "{host}");
        }
        for host in ["evil.example:8000", "127.0.0.1.evil.example", "10.0.0.2"] {
            let h = headers(&[(header::HOST, host)]);
            assert_eq!(check(None, None, &h), Verdict::ForeignHost, "{host}");
        }
        assert_eq!(check(None, None, &HeaderMap::new()), Verdict::ForeignHost);
    }

    #[test]
    fn tokens_are_random_and_compared_exactly() {
        let (a, b) = (random_token().unwrap(), random_token().unwrap());
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
        assert!(same(&a, &a.clone()) && !same(&a, &b) && !same("a", "ab"));
    }
}
