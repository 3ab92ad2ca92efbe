//! The results layout, from hand-built records: the files, their columns and values, the
//! hash line, the summary's tables and the figures.

use ephe_report::{
    FinalEvaluation, Results, ResultsSpec, Row, RunRecord, config_and_hash, stats, write_results,
};
use std::path::Path;

fn row(iteration: u64, mean: f64, eval: Option<f64>) -> Row {
    Row {
        iteration,
        mean_return: mean,
        max_return: mean + 1.0,
        min_return: mean - 1.0,
        eval_return: eval,
        mean_std: Some(0.5),
        diverged: false,
    }
}

fn spec() -> ResultsSpec {
    ResultsSpec {
        name: "toy".into(),
        title: "A toy".into(),
        description: "Two methods, two runs.".into(),
        task: "toy_task".into(),
        seed: "7".into(),
        runs: 2,
        iterations: 3,
        config_toml: "seed = 7\nmethod = \"ephe\"\n".into(),
        param_names: vec!["p0".into(), "p1".into()],
        success_return: Some(2.5),
        success_figure: true,
        parameters_figure: true,
        ..ResultsSpec::default()
    }
}

fn runs() -> Vec<RunRecord> {
    let mut out = Vec::new();
    for (label, base) in [("a", 1.0), ("b", 2.0)] {
        for run in 0..2 {
            let b = base + run as f64;
            out.push(RunRecord {
                label: label.into(),
                run,
                rows: (1..=3).map(|i| row(i, b + i as f64, Some(b))).collect(),
                final_params: vec![b, -b],
                evaluation: Some(FinalEvaluation {
                    mean: b,
                    successes: 9 + run,
                    episodes: 10,
                    success: run == 1,
                }),
                diverged_at: None,
            });
        }
    }
    out
}

fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(String::from)
        .collect()
}

#[test]
fn the_hash_is_the_first_16_hex_digits_of_the_bodys_sha256() {
    // printf 'seed = 7\nmethod = "ephe"\n' | sha256sum
    let (text, hash) = config_and_hash("toy", "seed = 7\nmethod = \"ephe\"\n");
    assert_eq!(hash, "dd960aea4a2215cd");
    assert_eq!(
        text,
        format!(
            "# ephe experiment toy, fully resolved (defaults filled in).\n# config sha256 {hash}\nseed = 7\nmethod = \"ephe\"\n"
        )
    );
    let (_, other) = config_and_hash("toy", "seed = 8\n");
    assert_ne!(hash, other);
}

#[test]
fn the_directory_has_every_file_with_the_clis_columns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    write_results(&out, &spec(), &runs(), 1.23456).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let expected = [
        "config.toml",
        "curves.csv",
        "curves.png",
        "curves.svg",
        "eval_curves.png",
        "eval_curves.svg",
        "final.csv",
        "parameters.png",
        "parameters.svg",
        "success.png",
        "success.svg",
        "summary.md",
        "timing.json",
    ];
    assert_eq!(names, expected);

    let config = lines(&out.join("config.toml"));
    let hash = config[1]
        .strip_prefix("# config sha256 ")
        .unwrap()
        .to_string();
    let curves = lines(&out.join("curves.csv"));
    assert_eq!(curves[0], format!("# config sha256 {hash}"));
    assert_eq!(
        curves[1],
        "method,run,iteration,mean_return,max_return,min_return,eval_return,mean_std,diverged"
    );
    assert_eq!(curves.len(), 2 + 4 * 3);
    assert_eq!(curves[2], "a,0,1,2,3,1,1,0.5,0");
    assert_eq!(curves[13], "b,1,3,6,7,5,3,0.5,0");

    let fin = lines(&out.join("final.csv"));
    assert_eq!(fin[0], format!("# config sha256 {hash}"));
    assert_eq!(
        fin[1],
        "method,run,eval_return,eval_successes,success,diverged_at,p0,p1"
    );
    assert_eq!(fin[2], "a,0,1,9,0,,1,-1");
    assert_eq!(fin[5], "b,1,3,10,1,,3,-3");

    assert_eq!(
        std::fs::read_to_string(out.join("timing.json")).unwrap(),
        "{\"seconds\":1.235}\n"
    );

    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.starts_with("# A toy\n\nTwo methods, two runs.\n\nTask `toy_task`; 2 runs of 3 iterations per method; seed 7; config sha256 `"));
    // Method a at iteration 3: mean returns 4 and 5, so 4.5 ± 0.5.
    assert!(summary.contains("| method | it. 1 | it. 3 |\n|---|---:|---:|\n| a | 2.5 ± 0.5 | 4.5 ± 0.5 |\n| b | 3.5 ± 0.5 | 5.5 ± 0.5 |\n"), "{summary}");
    // One success of two: Wilson 9.5-90.5 %.
    assert!(
        summary.contains("| a | 1.5 ± 0.5 | 1/2 | 50 % (9-91 %) | 0 | 5.000e-1 |"),
        "{summary}"
    );
    assert!(summary.contains("![curves.png](curves.png)\n\n![eval_curves.png](eval_curves.png)\n\n![success.png](success.png)\n\n![parameters.png](parameters.png)\n"));
    assert!(
        !summary.contains("| paper |"),
        "no paper column without references"
    );

    for stem in ["curves", "eval_curves", "success", "parameters"] {
        let png = std::fs::read(out.join(format!("{stem}.png"))).unwrap();
        assert!(
            png.len() > 1000 && png.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{stem}.png"
        );
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{stem}.svg"
        );
    }
    // The success return is a dashed line with a legend entry.
    let svg = std::fs::read_to_string(out.join("curves.svg")).unwrap();
    assert!(svg.contains("success return"));
    // No temporaries left behind.
    assert!(!names.iter().any(|n| n.starts_with('.')));
}

#[test]
fn wilson_interval_by_hand() {
    // 1 of 2: p = 0.5, z^2 = 3.8415; centre = (0.5 + 3.8415/4) / (1 + 3.8415/2) = 0.5;
    // half = 1.96 sqrt(0.125 + 3.8415/16) / 2.92073 = 0.40545.
    let (lo, hi) = stats::wilson(1, 2);
    assert!(
        (lo - 0.094_55).abs() < 1e-4 && (hi - 0.905_45).abs() < 1e-4,
        "{lo} {hi}"
    );
    // 18 of 20 (Table 1's scale): 69.90 %-97.21 %.
    let (lo, hi) = stats::wilson(18, 20);
    assert!(
        (lo - 0.6990).abs() < 1e-3 && (hi - 0.9721).abs() < 1e-3,
        "{lo} {hi}"
    );
}

#[test]
fn runs_that_stop_early_and_missing_evaluations() {
    let mut spec = spec();
    spec.success_figure = false;
    spec.parameters_figure = false;
    spec.paper_success = Some([("a".to_string(), 0.65)].into_iter().collect());
    let mut runs = runs();
    runs[1].rows.truncate(1); // a, run 1 stopped after one iteration
    for r in &mut runs[2..] {
        for row in &mut r.rows {
            row.eval_return = None;
        }
        r.evaluation = None;
    }
    let results = Results::new(&spec, &runs).unwrap();
    let a = &results.summaries[0];
    assert_eq!(a.train_n, [2, 1, 1]);
    assert_eq!(a.train[2], (4.0, 0.0));
    let b = &results.summaries[1];
    assert_eq!(b.eval_n, [0, 0, 0]);
    assert_eq!(b.final_eval, [0.0, 0.0]);
    let curves = results.curves_csv().unwrap();
    assert!(curves.contains("\nb,0,1,3,4,2,,0.5,0\n"), "{curves}");
    let fin = results.final_csv().unwrap();
    assert!(fin.contains("\nb,0,0,0,0,,2,-2\n"), "{fin}");
    let md = results.summary_markdown(&[], "\n## More\n\nText.\n");
    assert!(md.contains("| paper | diverged runs |"));
    assert!(
        md.contains("| 65 % | 0 |") && md.contains("| - | 0 |"),
        "{md}"
    );
    assert!(md.contains("\n## More\n\nText.\n\n## Figures\n"), "{md}");
    let dir = tempfile::tempdir().unwrap();
    let files = results.write_figures(dir.path()).unwrap();
    assert_eq!(files.len(), 4);
}

#[test]
fn mismatched_parameters_and_empty_specs_are_refused() {
    let mut runs = runs();
    runs[0].final_params.push(0.0);
    let err = Results::new(&spec(), &runs).unwrap_err().to_string();
    assert!(
        err.contains("3 final parameters but the spec names 2"),
        "{err}"
    );
    let spec = ResultsSpec {
        iterations: 0,
        ..spec()
    };
    assert!(Results::new(&spec, &[]).is_err());
}

/// An iteration whose mean no run evaluated (a Python run with `eval_every` > 1) shows "-"
/// in the evaluation table, not "NaN ± 0.0"; the training table is unchanged.
#[test]
fn iterations_without_an_evaluation_show_a_dash() {
    let mut runs = runs();
    for r in &mut runs {
        r.rows[0].eval_return = None;
    }
    let spec = spec();
    let results = Results::new(&spec, &runs).unwrap();
    let md = results.summary_markdown(&[], "");
    let eval = md.split("## Evaluation curves").nth(1).unwrap();
    let row_a = eval.lines().find(|l| l.starts_with("| a |")).unwrap();
    assert!(row_a.starts_with("| a | - | "), "{row_a}");
    assert!(!row_a.contains("NaN"), "{row_a}");
    let train = md.split("## Learning curves").nth(1).unwrap();
    let train_a = train.lines().find(|l| l.starts_with("| a |")).unwrap();
    assert!(!train_a.contains(" - |"), "{train_a}");
}
