//! The page, compiled into the binary: no build step, nothing fetched from elsewhere, so it
//! works offline.

/// The page.
pub const INDEX: &str = include_str!("../assets/index.html");
/// Its script.
pub const APP_JS: &str = include_str!("../assets/app.js");
/// Its style sheet.
pub const STYLE_CSS: &str = include_str!("../assets/style.css");
