//! Your own environment, a linear policy, EPHE: `cargo run --release --example own_task`.
use ephe::runner::{Parallel, Runner, StopRules};
use ephe::{EpheConfig, Optimizer, Weights};
use ephe_envs::generic::{EpisodicEnv, Linear, ParamPolicy, Transition, rollout};

/// A cart on a line to be brought to 0 and held: observation (x, v), action a force.
struct Cart {
    x: f64,
    v: f64,
    t: usize,
}
impl EpisodicEnv for Cart {
    fn observation_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn reset(&mut self, seed: u64, obs: &mut [f64]) {
        *self = Cart {
            x: 1.0 + (seed % 100) as f64 / 50.0,
            v: 0.0,
            t: 0,
        };
        obs.copy_from_slice(&[self.x, self.v]);
    }
    fn step(&mut self, u: &[f64], obs: &mut [f64]) -> Transition {
        (self.v, self.t) = (self.v + 0.05 * u[0], self.t + 1);
        self.x += 0.05 * self.v;
        obs.copy_from_slice(&[self.x, self.v]);
        Transition {
            reward: -self.x * self.x,
            terminated: false,
            truncated: self.t == 200,
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let policy = Linear::new(2, 1).with_clip(-2.0, 2.0); // a = clip(w . (x, v) + b)
    let mut opt = EpheConfig::new(vec![0.0; policy.dim()], 1.0)
        .weights(Weights::Rank)
        .build()?;
    let episode = |p: &[f64], c: ephe::EvalContext| {
        let (mut env, mut pi) = (
            Cart {
                x: 0.0,
                v: 0.0,
                t: 0,
            },
            policy.clone(),
        );
        rollout(&mut env, &mut pi, p, c.seed, 1000).map(|r| r.ret) // Err: an invalid episode
    };
    let out = Runner::new(&mut opt)
        .stop(StopRules::generations(50))
        .run(&mut Parallel(episode))?;
    let best = out.progress.best_return.unwrap_or(f64::NAN);
    println!(
        "{} after {} generations; best return {best:.2}; policy {:?}",
        out.stop,
        out.reports.len(),
        opt.mean()
    );
    Ok(())
}
