//! The README's Rust snippets ("Your own task, in Rust"), compiled and run as this crate's
//! doctests; the lines hidden with `# ` set them up. The test below fails when the README
//! shows anything but their visible lines, block for block.
//!
//! ```
//! # use ephe::runner::{Parallel, Runner, StopRules};
//! # use ephe::{EpheConfig, Optimizer, Weights};
//! # use ephe_envs::generic::{EpisodicEnv, Linear, ParamPolicy, Transition, rollout};
//! # #[derive(Clone)]
//! # struct Cart { x: f64, v: f64, t: usize }
//! # impl EpisodicEnv for Cart {
//! #     fn observation_dim(&self) -> usize { 2 }
//! #     fn action_dim(&self) -> usize { 1 }
//! #     fn reset(&mut self, seed: u64, obs: &mut [f64]) {
//! #         *self = Cart { x: 1.0 + (seed % 100) as f64 / 50.0, v: 0.0, t: 0 };
//! #         obs.copy_from_slice(&[self.x, self.v]);
//! #     }
//! #     fn step(&mut self, u: &[f64], obs: &mut [f64]) -> Transition {
//! #         (self.v, self.t) = (self.v + 0.05 * u[0], self.t + 1);
//! #         self.x += 0.05 * self.v;
//! #         obs.copy_from_slice(&[self.x, self.v]);
//! #         Transition { reward: -self.x * self.x, terminated: false, truncated: self.t == 200 }
//! #     }
//! # }
//! let policy = Linear::new(2, 1).with_clip(-2.0, 2.0); // a = clip(w . (x, v) + b)
//! let mut opt = EpheConfig::new(vec![0.0; policy.dim()], 1.0).weights(Weights::Rank).build()?;
//! let episode = |p: &[f64], c: ephe::EvalContext| {
//!     let (mut env, mut pi) = (Cart { x: 0.0, v: 0.0, t: 0 }, policy.clone());
//!     rollout(&mut env, &mut pi, p, c.seed, 1000).map(|r| r.ret) // Err: an invalid episode
//! };
//! let out = Runner::new(&mut opt).stop(StopRules::generations(50)).run(&mut Parallel(episode))?;
//! let policy_to_deploy = opt.mean();
//! # assert_eq!(out.reports.len(), 50);
//! # assert!(out.progress.best_return.is_some_and(|b| b > -200.0), "{:?}", out.progress.best_return);
//! # assert_eq!(policy_to_deploy.len(), 3);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ```
//! use ephe::{EpheConfig, Optimizer};
//! # fn my_episode(theta: &[f64]) -> f64 {
//! #     1.0 / (1.0 + theta.iter().map(|t| (t - 0.5) * (t - 0.5)).sum::<f64>())
//! # }
//! let mut opt = EpheConfig::new(vec![0.0; 3], 2.0).seed(7).build()?; // N = 20, K = 10
//! for _ in 0..60 {
//!     let returns: Vec<f64> = opt.ask().iter().map(|theta| my_episode(theta)).collect();
//!     let report = opt.tell(&returns)?; // returns must be > 0 for EPHE's raw weights
//! }
//! let policy = opt.mean(); // the deterministic policy to deploy
//! # assert!(my_episode(policy) > 0.5, "{policy:?}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#[cfg(test)]
mod tests {
    /// The code blocks of a Markdown text (fenced with three backticks and `lang`), each as
    /// its lines.
    fn blocks(text: &str, lang: &str) -> Vec<Vec<String>> {
        let fence = format!("```{lang}");
        let (mut out, mut current): (Vec<Vec<String>>, Option<Vec<String>>) = (vec![], None);
        for line in text.lines() {
            match &mut current {
                None if line.trim_end() == fence => current = Some(Vec::new()),
                Some(lines) if line.trim_end() == "```" => {
                    out.push(std::mem::take(lines));
                    current = None;
                }
                Some(lines) => lines.push(line.to_string()),
                None => {}
            }
        }
        out
    }

    #[test]
    fn the_readme_shows_the_doctests_visible_lines() {
        let module: String = include_str!("readme.rs")
            .lines()
            .filter_map(|l| l.strip_prefix("//!"))
            .map(|l| l.strip_prefix(' ').unwrap_or(l))
            .collect::<Vec<_>>()
            .join("\n");
        let doctests: Vec<Vec<String>> = blocks(&module, "")
            .into_iter()
            .map(|b| b.into_iter().filter(|l| !l.starts_with("# ")).collect())
            .collect();
        let readme = blocks(include_str!("../../../README.md"), "rust");
        assert_eq!(doctests.len(), 2, "the module's doctests");
        assert_eq!(
            readme, doctests,
            "README.md's Rust blocks and src/readme.rs"
        );
    }
}
