//! The experiment's part of `summary.md` (the generic tables are [`ephe_report`]'s): each
//! of the paper's claims checked against our numbers, agreeing or not, and the discussion.

use super::output::MethodSummary;
use super::spec::{Claim, ExperimentSpec};
use ephe_report::layout::pm;
use ephe_report::stats::wilson;
use std::fmt::Write;

/// The verdict on one claim, with the numbers behind it.
#[derive(Debug, Clone)]
pub struct Verdict {
    /// The claim.
    pub text: String,
    /// "agrees", "disagrees" or "not checked".
    pub verdict: &'static str,
    /// Our numbers.
    pub evidence: String,
}

/// Checks every claim of the experiment.
pub fn verdicts(spec: &ExperimentSpec, sums: &[MethodSummary]) -> Vec<Verdict> {
    let get = |label: &str| sums.iter().find(|s| s.label == label);
    spec.claims
        .iter()
        .map(|claim| match claim {
            Claim::Ahead {
                text,
                method,
                others,
                from,
                to,
            }
            | Claim::Behind {
                text,
                method,
                others,
                from,
                to,
            } => {
                let ahead = matches!(claim, Claim::Ahead { .. });
                let to = to.unwrap_or(spec.iterations).min(spec.iterations);
                if *from > spec.iterations || *from == 0 {
                    return Verdict {
                        text: text.clone(),
                        verdict: "not checked",
                        evidence: format!("the run has {} iterations", spec.iterations),
                    };
                }
                let a = get(method).expect("claim labels are validated");
                let mut failures = Vec::new();
                for o in others {
                    let Some(b) = get(o) else { continue };
                    let bad: Vec<u64> = (*from..=to)
                        .filter(|&i| {
                            let (x, y) = (a.train[i as usize - 1].0, b.train[i as usize - 1].0);
                            if ahead { x <= y } else { x >= y }
                        })
                        .collect();
                    if !bad.is_empty() {
                        failures.push(format!(
                            "not {} {o} at {} of iterations {from}..{to} (first {})",
                            if ahead { "above" } else { "below" },
                            bad.len(),
                            bad[0]
                        ));
                    }
                }
                let mut evidence = String::new();
                for it in [*from, to] {
                    let vals: Vec<String> = std::iter::once(method)
                        .chain(others)
                        .filter_map(|l| get(l).map(|s| format!("{l} {}", pm(s.train[it as usize - 1]))))
                        .collect();
                    let _ = write!(evidence, "at {it}: {}; ", vals.join(", "));
                }
                evidence.push_str(&failures.join("; "));
                Verdict {
                    text: text.clone(),
                    verdict: if failures.is_empty() { "agrees" } else { "disagrees" },
                    evidence: evidence.trim_end_matches("; ").to_string(),
                }
            }
            Claim::Value {
                text,
                method,
                iteration,
                paper,
            } => {
                if *iteration > spec.iterations || *iteration == 0 {
                    return Verdict {
                        text: text.clone(),
                        verdict: "not checked",
                        evidence: format!("the run has {} iterations", spec.iterations),
                    };
                }
                let s = get(method).expect("validated label");
                let (m, e) = s.train[*iteration as usize - 1];
                let agrees = (paper - m).abs() <= 2.0 * e;
                Verdict {
                    text: text.clone(),
                    verdict: if agrees { "agrees" } else { "disagrees" },
                    evidence: format!(
                        "ours {} at iteration {iteration} (the paper: {paper}); agreement means the paper's value within 2 s.e.",
                        pm((m, e))
                    ),
                }
            }
            Claim::Success {
                text,
                method,
                paper,
            } => {
                let s = get(method).expect("validated label");
                let (lo, hi) = wilson(s.successes, s.runs);
                Verdict {
                    text: text.clone(),
                    verdict: if (lo..=hi).contains(paper) { "agrees" } else { "disagrees" },
                    evidence: format!(
                        "ours {}/{} = {:.0} % (95 % Wilson {:.0}-{:.0} %), the paper {:.0} %",
                        s.successes,
                        s.runs,
                        100.0 * s.successes as f64 / s.runs as f64,
                        100.0 * lo,
                        100.0 * hi,
                        100.0 * paper
                    ),
                }
            }
            Claim::EvalAtLeast {
                text,
                method,
                others,
                iterations,
                tolerance,
            } => {
                if let Some(&bad) = iterations.iter().find(|&&i| i == 0 || i > spec.iterations) {
                    return Verdict {
                        text: text.clone(),
                        verdict: "not checked",
                        evidence: format!(
                            "iteration {bad}: the run has {} iterations",
                            spec.iterations
                        ),
                    };
                }
                let a = get(method).expect("validated label");
                let mut ok = true;
                let mut evidence = Vec::new();
                for &it in iterations {
                    let x = a.eval[it as usize - 1];
                    let mut parts = vec![format!("{method} {}", pm(x))];
                    for o in others {
                        let Some(b) = get(o) else { continue };
                        let y = b.eval[it as usize - 1];
                        let holds = x.0 >= y.0 - tolerance * y.0.abs();
                        ok &= holds;
                        parts.push(format!(
                            "{o} {} ({:+.2} %{})",
                            pm(y),
                            100.0 * (x.0 - y.0) / y.0.abs().max(f64::MIN_POSITIVE),
                            if holds { "" } else { ", short" }
                        ));
                    }
                    evidence.push(format!("at {it}: {}", parts.join(", ")));
                }
                Verdict {
                    text: text.clone(),
                    verdict: if ok { "agrees" } else { "disagrees" },
                    evidence: format!(
                        "{}; evaluation returns, the difference relative to each other method (allowed shortfall {:.1} %)",
                        evidence.join("; "),
                        100.0 * tolerance
                    ),
                }
            }
            Claim::SuccessesAtLeast { text, method, runs } => {
                let s = get(method).expect("validated label");
                if *runs > s.runs {
                    return Verdict {
                        text: text.clone(),
                        verdict: "not checked",
                        evidence: format!("the experiment has {} runs", s.runs),
                    };
                }
                let (lo, hi) = wilson(s.successes, s.runs);
                Verdict {
                    text: text.clone(),
                    verdict: if s.successes >= *runs { "agrees" } else { "disagrees" },
                    evidence: format!(
                        "{}/{} succeed (95 % Wilson {:.0}-{:.0} %); the claim needs {runs}",
                        s.successes,
                        s.runs,
                        100.0 * lo,
                        100.0 * hi
                    ),
                }
            }
            Claim::MostSuccessful { text, method } => {
                let s = get(method).expect("validated label");
                let rate = |s: &MethodSummary| s.successes as f64 / s.runs as f64;
                let best = sums.iter().all(|o| rate(o) <= rate(s));
                let all: Vec<String> = sums
                    .iter()
                    .map(|o| format!("{} {}/{}", o.label, o.successes, o.runs))
                    .collect();
                Verdict {
                    text: text.clone(),
                    verdict: if best { "agrees" } else { "disagrees" },
                    evidence: all.join(", "),
                }
            }
        })
        .collect()
}

/// The experiment's sections of `summary.md`, after the generic tables: the paper's claims
/// checked against our numbers, and the developers' discussion.
pub fn extra_markdown(spec: &ExperimentSpec, sums: &[MethodSummary]) -> String {
    let mut s = String::new();
    let verdicts = verdicts(spec, sums);
    if !verdicts.is_empty() {
        let _ = writeln!(s, "\n## The paper's claims\n");
        let _ = writeln!(s, "| claim | our run | numbers |\n|---|---|---|");
        for v in &verdicts {
            let _ = writeln!(s, "| {} | **{}** | {} |", v.text, v.verdict, v.evidence);
        }
    }
    if !spec.discussion.is_empty() {
        let _ = writeln!(
            s,
            "\n## Discussion\n\n{}\n\n*Written by the ephe developers after running this file with seed {}; \
             if you changed the file, check it against the tables above.*",
            spec.discussion.trim(),
            spec.seed
        );
    }
    s
}
