//! The page's files, built into the binary (`include_str!`): nothing is fetched from
//! elsewhere, so the page works offline. The script writes text with `textContent` only
//! and shows charts through `<img>` (an SVG there runs no script), so nothing read from a
//! run can inject markup.

/// The index of runs.
pub const INDEX_HTML: &str = include_str!("../assets/index.html");
/// A run's page (its id is read from the address).
pub const RUN_HTML: &str = include_str!("../assets/run.html");
/// The script of both pages: polls the JSON API once a second.
pub const APP_JS: &str = include_str!("../assets/app.js");
/// The style of both pages.
pub const STYLE_CSS: &str = include_str!("../assets/style.css");
