//! The tasks of the EPHE paper (Wang, Uchibe, Doya 2016), as specified in
//! `shared/TASKS.md`: pendulum swing-up with limited torque, cart-pole balancing, and the
//! two-wheeled smartphone robot that bounces off its bumper, stands up and balances.
//!
//! # How the pieces connect
//! - An environment implements [`Env`] with gymnasium's meaning: [`Env::reset`] from a seed,
//!   [`Env::step`] with an action, a [`Step`] with observation, reward, `terminated` and
//!   `truncated`. Its physical constants live in a config struct whose defaults are
//!   TASKS.md's ([`PendulumConfig`], [`CartPoleConfig`], [`RobotConfig`]).
//! - A [`Policy`] maps observations to actions deterministically: [`RbfPolicy`],
//!   [`LinearPolicy`], [`SwitchingController`] (linear stabilizer + CPG destabilizer).
//! - Your own task: [`generic::EpisodicEnv`] (vector observations and actions) and
//!   [`generic::ParamPolicy`] (a policy set by a parameter vector: [`generic::Linear`] with
//!   bias and clipping, [`generic::Rbf`], [`generic::Switching`]) meet in
//!   [`generic::rollout`]; the paper's environments plug in through
//!   [`generic::ScalarAction`].
//! - A [`Task`] joins an environment, its policy and the horizon into one black box:
//!   parameters and an episode seed in, an [`Episode`] out; plus the task's deterministic
//!   evaluation protocol ([`Task::evaluate`]).
//!
//! ```
//! use ephe_envs::Task;
//! let task = Task::cartpole();
//! let lqr = [10.0, 11.1, 66.3, 17.2];
//! let episode = task.episode(&lqr, 7)?;
//! assert!(episode.success && episode.ret > 900.0);
//! # Ok::<(), ephe_envs::EnvError>(())
//! ```

// Every public fallible function says how it fails (CI runs clippy with -D warnings).
#![warn(clippy::missing_errors_doc)]

pub mod batch;
pub mod cartpole;
pub mod controller;
pub mod env;
pub mod error;
pub mod generic;
pub mod math;
pub mod pendulum;
pub mod policy;
#[cfg(any(test, doctest))]
mod readme;
pub mod robot;
pub mod task;

pub use cartpole::{CartPole, CartPoleConfig};
pub use controller::SwitchingController;
pub use env::{Env, Step, quadratic_reward};
pub use error::EnvError;
pub use pendulum::{Pendulum, PendulumConfig};
pub use policy::{LinearPolicy, Policy, RbfPolicy};
pub use robot::{Robot, RobotConfig};
pub use task::{
    EndReason, Episode, Evaluation, Protocol, ProtocolEpisode, Task, TaskKind, Trajectory,
};
