//! Figures: the results layout's ([`ephe_report::plot`]), re-exported for the commands that
//! draw their own (`simulate`).

pub use ephe_report::plot::*;
