//! `ephe serve`: a live local web page for ephe runs.
//!
//! It shows every run found under the given paths ([`discover`]): `drive` and ask/tell
//! state files with their journals, `ephe run` experiment directories (finished, or in
//! progress through their job logs), and the Python and Ray run directories. The page
//! polls once a second; a background thread re-reads the files that changed every 0.4 s,
//! journals and logs incrementally ([`tail`]). The charts are drawn by `ephe-report`, the
//! code of `ephe run`'s figures ([`charts`]).
//!
//! It reads and never writes: every file is opened read-only and no lock is taken, so a
//! run being served cannot be disturbed. It binds 127.0.0.1 unless told otherwise, and a
//! token guards any other address ([`auth`]). See `docs/serve.md`.
//!
//! Modules: [`discover`] (finding runs), [`tail`] (reading appended lines), [`watch`] (one
//! run's view), [`catalog`] (the background refresh), [`charts`], [`auth`], [`app`] (the
//! routes) and the embedded page ([`assets`]).

// Every public fallible function says how it fails (CI runs clippy with -D warnings).
#![warn(clippy::missing_errors_doc)]

pub mod app;
pub mod assets;
pub mod auth;
pub mod catalog;
pub mod charts;
pub mod discover;
pub mod tail;
pub mod watch;

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;

/// What to serve and where.
#[derive(Debug, Clone)]
pub struct Options {
    /// The files and directories whose runs are shown.
    pub roots: Vec<PathBuf>,
    /// The address to listen on (port 0: any free port).
    pub bind: SocketAddr,
    /// The token requests must carry. None: a random one when `bind` is not loopback,
    /// none on loopback.
    pub token: Option<String>,
}

/// A server running in the background (see [`start`]).
#[derive(Debug)]
pub struct Running {
    /// The address it listens on (the real port when 0 was asked for).
    pub addr: SocketAddr,
    /// The token requests must carry, if any.
    pub token: Option<String>,
    catalog: Arc<catalog::Catalog>,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<std::thread::JoinHandle<()>>,
    refresher: Option<std::thread::JoinHandle<()>>,
}

impl Running {
    /// The address to open: `http://ADDR/`, with `?token=...` when a token is needed.
    pub fn url(&self) -> String {
        let host = match self.addr.ip() {
            IpAddr::V4(ip) if ip.is_unspecified() => "127.0.0.1".to_string(),
            IpAddr::V6(ip) if ip.is_unspecified() => "[::1]".to_string(),
            IpAddr::V6(ip) => format!("[{ip}]"),
            ip => ip.to_string(),
        };
        let mut url = format!("http://{host}:{}/", self.addr.port());
        if let Some(t) = &self.token {
            url.push_str("?token=");
            url.push_str(t);
        }
        url
    }

    /// Stops the server and the refresher and waits for them.
    pub fn stop(mut self) {
        self.shutdown_now();
    }

    fn shutdown_now(&mut self) {
        self.catalog.stop();
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(h) = self.server.take() {
            let _ = h.join();
        }
        if let Some(h) = self.refresher.take() {
            let _ = h.join();
        }
    }

    /// Waits until the server ends (it ends when stopped, or on an error).
    pub fn wait(mut self) {
        if let Some(h) = self.server.take() {
            let _ = h.join();
        }
        self.shutdown_now();
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.shutdown_now();
    }
}

/// Binds, reads the runs once, and serves in background threads.
///
/// # Errors
/// A root that does not exist, an address that cannot be bound, no random source for the
/// token.
pub fn start(options: Options) -> std::io::Result<Running> {
    let roots = discover::canonical_roots(&options.roots)?;
    let token = match options.token {
        Some(t) if t.is_empty() => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "the token is empty",
            ));
        }
        Some(t) => Some(t),
        None if options.bind.ip().is_loopback() => None,
        None => Some(auth::random_token()?),
    };
    let listener = std::net::TcpListener::bind(options.bind)?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let catalog = Arc::new(catalog::Catalog::default());
    let mut refresher = catalog::Refresher::new(roots);
    refresher.round(&catalog);
    let refresher = {
        let catalog = catalog.clone();
        std::thread::Builder::new()
            .name("ephe-serve-refresh".into())
            .spawn(move || refresher.run(catalog))?
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let state = Arc::new(app::AppState {
        catalog: catalog.clone(),
        token: token.clone(),
        port: addr.port(),
    });
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let listener = runtime.block_on(async { tokio::net::TcpListener::from_std(listener) })?;
    let server = std::thread::Builder::new()
        .name("ephe-serve-http".into())
        .spawn(move || {
            runtime.block_on(async move {
                let app = app::router(state);
                let served = axum::serve(listener, app)
                    .with_graceful_shutdown(async move {
                        let _ = rx.await;
                    })
                    .await;
                if let Err(e) = served {
                    eprintln!("ephe serve: {e}");
                }
            });
        })?;
    Ok(Running {
        addr,
        token,
        catalog,
        shutdown: Some(tx),
        server: Some(server),
        refresher: Some(refresher),
    })
}

/// `ephe serve`: starts, prints the address to open (with the token, if any) on stdout,
/// and serves until the process is interrupted.
///
/// # Errors
/// See [`start`].
pub fn run(options: Options) -> std::io::Result<()> {
    use std::io::Write;
    let roots: Vec<String> = options
        .roots
        .iter()
        .map(|r| r.display().to_string())
        .collect();
    let running = start(options)?;
    let runs = running.catalog.snapshot().runs.len();
    // One write, so a reader that takes the first line and goes does not end the server.
    let text = format!(
        "ephe serve: {}\nephe serve: {runs} run(s) under {}; read-only, refreshed every {} ms; Ctrl-C stops\n",
        running.url(),
        roots.join(", "),
        catalog::REFRESH.as_millis()
    );
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()?;
    drop(out);
    running.wait();
    Ok(())
}
