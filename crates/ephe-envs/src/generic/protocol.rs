//! A user's environment evaluated by a [`Protocol`]: the same value the paper's tasks are
//! evaluated by, start states, seeds, quiet episodes and a success count.

use super::{EpisodicEnv, ParamPolicy, run_episode};
use crate::error::EnvError;
use crate::task::{EndReason, Episode, Evaluation, Protocol};

/// Checks a protocol against an environment: at least one episode, `success_min` at most
/// their number, and each start state of the environment's
/// [`state_dim`](EpisodicEnv::state_dim) finite values (an environment of `state_dim` 0
/// takes none).
///
/// # Errors
/// [`EnvError::InvalidProtocol`] saying what to change.
pub fn check_protocol<E: EpisodicEnv + ?Sized>(
    env: &E,
    protocol: &Protocol,
) -> Result<(), EnvError> {
    let dim = env.state_dim();
    if dim == 0
        && let Some(k) = protocol.episodes.iter().position(|e| e.start.is_some())
    {
        return Err(EnvError::InvalidProtocol(format!(
            "episode {k} gives a start state, and this environment takes none (its EpisodicEnv::state_dim is 0; implement state_dim and reset_to); give start = None"
        )));
    }
    protocol.check_shape(dim, &[], || {
        format!("the environment's state has {dim} values")
    })
}

/// The evaluation of `params` by `protocol` on a user's environment: each episode in order,
/// from its start state ([`EpisodicEnv::reset_to`]) or from its seed, at most `max_steps`
/// steps, with the noise off for a quiet protocol ([`EpisodicEnv::set_quiet`], turned on
/// again after); an episode succeeds when the environment says so
/// ([`EpisodicEnv::success`]; an environment without a success rule counts none), and the
/// evaluation when at least `success_min` did.
///
/// # Errors
/// Those of [`check_protocol`], of the policy's [`set_params`](ParamPolicy::set_params)
/// and of [`EpisodicEnv::set_quiet`], before any episode; and [`EpisodicEnv::reset_to`]'s
/// at the first episode with a start state it refuses (an environment that gives a
/// `state_dim` but keeps the default `reset_to`), after the episodes before it.
pub fn evaluate_protocol<E, P>(
    env: &mut E,
    policy: &mut P,
    params: &[f64],
    protocol: &Protocol,
    max_steps: usize,
) -> Result<Evaluation, EnvError>
where
    E: EpisodicEnv + ?Sized,
    P: ParamPolicy + ?Sized,
{
    check_protocol(env, protocol)?;
    policy.set_params(params)?;
    env.set_quiet(protocol.quiet)?;
    let mut obs = vec![0.0; env.observation_dim()];
    let mut episodes = Vec::with_capacity(protocol.episodes.len());
    let mut failed = None;
    for e in &protocol.episodes {
        match &e.start {
            Some(s) => {
                if let Err(error) = env.reset_to(s, e.seed, &mut obs) {
                    failed = Some(error);
                    break;
                }
            }
            None => env.reset(e.seed, &mut obs),
        }
        let r = run_episode(env, policy, &mut obs, max_steps, &mut ());
        episodes.push(Episode {
            ret: r.ret,
            steps: r.steps,
            end: if r.terminated {
                EndReason::Terminated
            } else {
                EndReason::Truncated
            },
            success: env.success().unwrap_or(false),
            trajectory: None,
        });
    }
    let restored = if protocol.quiet {
        env.set_quiet(false)
    } else {
        Ok(())
    };
    // A start the environment refused is the error to report, before one of restoring.
    match failed {
        Some(error) => Err(error),
        None => restored.map(|()| Evaluation::with_threshold(&episodes, protocol.success_min)),
    }
}
