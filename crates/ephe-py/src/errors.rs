//! The Python exceptions: one class per kind of library error, each a subclass of
//! `ephe.EpheError` (itself a `ValueError`), carrying the Rust error's fields as attributes,
//! so that callers (the Ray bridge among them) read fields instead of parsing messages.
//!
//! | class | Rust errors | attributes |
//! |---|---|---|
//! | `SettingError` | a setting out of range or missing, bounds, the stop rules | `key` (or None) |
//! | `TellError` | a tell without ask, a wrong count, a NaN or non-positive return | `generation`, `index`, `value` (None where unknown) |
//! | `UpdateError` | an update that diverged or overflowed | `method` |
//! | `InvalidEpisode` | a candidate invalid on every attempt | `candidate`, `generation`, `attempts`, `reason` |
//! | `StateInUse` | another process holds a state file's lock | `path`, `pid` (or None) |
//! | `StateError` | not a state file, an inconsistent state, a file that failed | `kind` (the `io::ErrorKind` of a failed I/O call, e.g. `"NotFound"`, or None) |

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::any::Any;
use std::fmt::Display;

pyo3::create_exception!(
    ephe,
    EpheError,
    PyValueError,
    "An invalid setting, input or state: the message is the Rust library's and says what to change."
);
pyo3::create_exception!(
    ephe,
    SettingError,
    EpheError,
    "A setting out of its range or missing; `key` names it where the library knows it (else None)."
);
pyo3::create_exception!(
    ephe,
    TellError,
    EpheError,
    "A tell the optimizer cannot take; it is unchanged. `generation`, `index` and `value` where known."
);
pyo3::create_exception!(
    ephe,
    UpdateError,
    EpheError,
    "An update that diverged or overflowed; the optimizer is unchanged. `method` names it."
);
pyo3::create_exception!(
    ephe,
    InvalidEpisode,
    EpheError,
    "A candidate's episode was invalid on every attempt: `candidate`, `generation`, `attempts`, `reason`."
);
pyo3::create_exception!(
    ephe,
    StateInUse,
    EpheError,
    "Another process holds the state file's lock: `path`, and `pid` when known (else None)."
);
pyo3::create_exception!(
    ephe,
    StateError,
    EpheError,
    "Not a state file of this version, an inconsistent state, or a file that could not be read or written."
);

/// Adds every exception class to the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("EpheError", py.get_type::<EpheError>())?;
    m.add("SettingError", py.get_type::<SettingError>())?;
    m.add("TellError", py.get_type::<TellError>())?;
    m.add("UpdateError", py.get_type::<UpdateError>())?;
    m.add("InvalidEpisode", py.get_type::<InvalidEpisode>())?;
    m.add("StateInUse", py.get_type::<StateInUse>())?;
    m.add("StateError", py.get_type::<StateError>())?;
    Ok(())
}

/// The Python exception for an error: the structured class of an [`ephe::Error`], a plain
/// `EpheError` with the message for anything else.
pub(crate) fn error<E: Display + 'static>(e: E) -> PyErr {
    match (&e as &dyn Any).downcast_ref::<ephe::Error>() {
        Some(library) => library_error(library, None),
        None => EpheError::new_err(e.to_string()),
    }
}

/// A value of an exception attribute.
enum Field {
    Int(u128),
    Float(f64),
    Text(String),
    None,
}

/// The exception of a library error, with `message` in place of its own when given.
pub(crate) fn library_error(e: &ephe::Error, message: Option<String>) -> PyErr {
    use Field::{Float, Int, None as Null, Text};
    use ephe::Error as E;
    let text = message.unwrap_or_else(|| e.to_string());
    let key = |k: &str| vec![("key", Text(k.to_string()))];
    let (err, fields) = match e {
        E::EmptyPopulation | E::OddSymmetricPopulation { .. } | E::PopulationTooSmall { .. } => {
            (SettingError::new_err(text), key("population"))
        }
        E::EliteOutOfRange { .. } => (SettingError::new_err(text), key("elite")),
        E::EmptyMean => (SettingError::new_err(text), key("initial_mean")),
        E::DimensionMismatch { name, .. } | E::Missing { name, .. } | E::TooLarge { name, .. } => {
            (SettingError::new_err(text), key(name))
        }
        E::NotPositive { name, index, value } | E::NotFinite { name, index, value } => (
            SettingError::new_err(text),
            vec![
                ("key", Text(name.to_string())),
                ("index", Int(*index as u128)),
                ("value", Float(*value)),
            ],
        ),
        E::InvalidBounds(_) => (SettingError::new_err(text), key("bounds")),
        E::InvalidSetting(_) | E::NoBudget => (SettingError::new_err(text), vec![("key", Null)]),
        E::TellWithoutAsk { generation } | E::WrongReturnCount { generation, .. } => (
            TellError::new_err(text),
            vec![
                ("generation", Int(*generation as u128)),
                ("index", Null),
                ("value", Null),
            ],
        ),
        E::NonFiniteReturn { index, value } | E::NonPositiveReturn { index, value } => (
            TellError::new_err(text),
            vec![
                ("generation", Null),
                ("index", Int(*index as u128)),
                ("value", Float(*value)),
            ],
        ),
        E::BadReturns(_) => (
            TellError::new_err(text),
            vec![("generation", Null), ("index", Null), ("value", Null)],
        ),
        E::Diverged { method, .. } | E::Overflow { method, .. } => (
            UpdateError::new_err(text),
            vec![("method", Text(method.to_string()))],
        ),
        E::TooManyInvalid {
            generation,
            sample,
            attempts,
            reason,
        } => (
            InvalidEpisode::new_err(text),
            vec![
                ("candidate", Int(*sample as u128)),
                ("generation", Int(*generation as u128)),
                ("attempts", Int(*attempts as u128)),
                ("reason", Text(reason.clone())),
            ],
        ),
        E::InUse { path, holder } => (
            StateInUse::new_err(text),
            vec![
                ("path", Text(path.clone())),
                ("pid", holder.map_or(Null, |p| Int(p as u128))),
            ],
        ),
        E::File { kind, .. } => (
            StateError::new_err(text),
            vec![("kind", kind.map_or(Null, |k| Text(format!("{k:?}"))))],
        ),
        E::NotAStateFile(_) | E::InvalidState(_) => {
            (StateError::new_err(text), vec![("kind", Null)])
        }
        _ => (EpheError::new_err(text), Vec::new()),
    };
    Python::attach(|py| {
        let value = err.value(py);
        for (name, field) in fields {
            // Setting an attribute on a fresh exception instance cannot fail in practice;
            // if it did, the exception would still carry its message.
            let _ = match field {
                Int(v) => value.setattr(name, v),
                Float(v) => value.setattr(name, v),
                Text(v) => value.setattr(name, v),
                Null => value.setattr(name, py.None()),
            };
        }
    });
    err
}
