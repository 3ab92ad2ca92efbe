//! Errors of the tasks.

/// What can go wrong when a task is given parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    /// The parameter vector has the wrong length.
    #[error("task {task} takes {expected} parameters ({order}), but {found} were given")]
    ParamCount {
        /// Task name.
        task: &'static str,
        /// Expected number of parameters.
        expected: usize,
        /// Number given.
        found: usize,
        /// The order of the parameters, spelled out.
        order: String,
    },
    /// A parameter is NaN or infinite.
    #[error("parameter {index} of task {task} is {value}; every parameter must be finite")]
    NonFiniteParam {
        /// Task name.
        task: &'static str,
        /// Index of the parameter.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An unknown task name.
    #[error("unknown task {0:?}; choose pendulum, cartpole or robot")]
    UnknownTask(String),
    /// An evaluation protocol that cannot be run on the task.
    #[error("evaluation protocol: {0}")]
    InvalidProtocol(String),
    /// A task's constant out of its range (a negative torque limit, a time step of 0, ...).
    #[error("task {task}: {message}")]
    InvalidConfig {
        /// Task name.
        task: &'static str,
        /// Which constant, what it must be, and what it is.
        message: String,
    },
    /// Two inputs that must have the same length do not.
    #[error("{what}: expected {expected}, got {found}")]
    LengthMismatch {
        /// What was counted, and what to change.
        what: &'static str,
        /// The length expected.
        expected: usize,
        /// The length given.
        found: usize,
    },
}
