//! The page's charts, drawn as SVG by `ephe-report`'s plotting code, the code of the
//! figures `ephe run` writes (same palette, fonts, legend column and bands):
//!
//! - a single run: `curve` (mean and max return per iteration, and the evaluation of the
//!   mean policy where logged) and `std` (the mean std of the search distribution);
//! - an experiment: `curve` and `eval`, mean ± s.e. over runs per method, drawn by
//!   [`ephe_report::layout::curve_chart`], the function of `curves.svg` and
//!   `eval_curves.svg`.

use crate::discover::Kind;
use crate::watch::RunView;
use ephe_report::layout::{curve_chart, summarise};
use ephe_report::plot::{LineChart, Series, render_svg};
use std::sync::{Arc, Mutex};

/// The chart names a run of this kind has.
pub fn names(kind: Kind) -> &'static [&'static str] {
    match kind {
        Kind::State => &["curve", "std"],
        Kind::Experiment => &["curve", "eval"],
    }
}

/// The chart `name` of `view`, drawn once per view (cached with it); None for a name the
/// run does not have.
pub fn chart(view: &RunView, name: &str) -> Option<Arc<String>> {
    if !names(view.kind).contains(&name) {
        return None;
    }
    let cache = view.charts.get_or_init(|| Mutex::new(Default::default()));
    let mut cache = match cache.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    };
    if let Some(svg) = cache.get(name) {
        return Some(svg.clone());
    }
    let svg = Arc::new(draw(view, name));
    cache.insert(name.to_string(), svg.clone());
    Some(svg)
}

fn draw(view: &RunView, name: &str) -> String {
    let chart = match (view.kind, name) {
        (Kind::State, "std") => single_std(view),
        (Kind::State, _) => single_curve(view),
        (Kind::Experiment, "eval") | (Kind::Experiment, _) => {
            let iterations = view
                .records
                .iter()
                .map(|r| r.rows.len() as u64)
                .max()
                .unwrap_or(0);
            let sums = summarise(&view.records, iterations);
            let runs = view.runs_per_method;
            if name == "eval" {
                curve_chart(
                    format!("{}: the mean policy, evaluated ({runs} runs)", view.title),
                    "evaluation return",
                    &sums,
                    |s| (&s.eval, &s.eval_n),
                )
            } else {
                curve_chart(
                    format!(
                        "{}: return per iteration, mean ± s.e. ({runs} runs)",
                        view.title
                    ),
                    "return",
                    &sums,
                    |s| (&s.train, &s.train_n),
                )
            }
        }
    };
    let note = format!("ephe serve, {} (live)", view.name);
    render_svg(&chart, &note).unwrap_or_else(|e| {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"600\" height=\"40\"><text x=\"4\" y=\"24\">{}</text></svg>",
            escape(&e.to_string())
        )
    })
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn series(label: &str, points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.into(),
        points,
        band: None,
    }
}

fn single_curve(view: &RunView) -> LineChart {
    let c = &view.curve;
    let pts = |f: &dyn Fn(&crate::watch::Point) -> Option<f64>| -> Vec<(f64, f64)> {
        c.iter()
            .filter_map(|p| {
                f(p).filter(|v| v.is_finite())
                    .map(|v| (p.iteration as f64, v))
            })
            .collect()
    };
    let mut s = vec![
        series("mean return", pts(&|p| Some(p.mean))),
        series("max return", pts(&|p| Some(p.max))),
    ];
    let eval = pts(&|p| p.eval);
    if !eval.is_empty() {
        s.push(series("evaluation of the mean", eval));
    }
    LineChart {
        title: format!("{}: return per iteration ({})", view.name, view.method),
        x_label: "iteration".into(),
        y_label: "return".into(),
        series: s,
    }
}

fn single_std(view: &RunView) -> LineChart {
    let pts = |f: &dyn Fn(&crate::watch::Point) -> Option<f64>| -> Vec<(f64, f64)> {
        view.curve
            .iter()
            .filter_map(|p| {
                f(p).filter(|v| v.is_finite())
                    .map(|v| (p.iteration as f64, v))
            })
            .collect()
    };
    let mut s = vec![series("mean std after the update", pts(&|p| p.std))];
    let sampled = pts(&|p| p.sample_std);
    if !sampled.is_empty() {
        s.push(series("spread of the evaluated parameters", sampled));
    }
    LineChart {
        title: format!("{}: mean std of the search distribution", view.name),
        x_label: "iteration".into(),
        y_label: "mean std".into(),
        series: s,
    }
}
