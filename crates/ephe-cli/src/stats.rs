//! Small statistics: the results layout's ([`ephe_report::stats`]), re-exported.

pub use ephe_report::stats::*;
