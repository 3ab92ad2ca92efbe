//! Settings given per parameter or as one scalar, and the candidate matrix.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// A setting given either as one scalar for every parameter or as one value per parameter.
///
/// In TOML and JSON a scalar is written as a number (`initial_std = 1.0`) and a vector as an
/// array (`initial_std = [1.0, 0.5]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(untagged)]
pub enum PerParam {
    /// The same value for every parameter.
    Scalar(f64),
    /// One value per parameter.
    Vector(Vec<f64>),
}

impl PerParam {
    /// Every value multiplied by `factor`.
    pub fn scaled(&self, factor: f64) -> PerParam {
        match self {
            PerParam::Scalar(v) => PerParam::Scalar(v * factor),
            PerParam::Vector(v) => PerParam::Vector(v.iter().map(|x| x * factor).collect()),
        }
    }
}

impl From<f64> for PerParam {
    fn from(v: f64) -> Self {
        PerParam::Scalar(v)
    }
}

impl From<Vec<f64>> for PerParam {
    fn from(v: Vec<f64>) -> Self {
        PerParam::Vector(v)
    }
}

impl PerParam {
    /// Expands to `dim` values, checking that each is finite and strictly positive.
    ///
    /// `name` is the setting's name as the user writes it, used in error messages.
    ///
    /// # Errors
    /// [`Error::DimensionMismatch`] for a vector of another length than `dim`,
    /// [`Error::NotPositive`] or [`Error::NotFinite`] for a value that is not finite and >
    /// 0 (naming `name`, the index and the value).
    pub fn positive(&self, name: &'static str, dim: usize) -> Result<Vec<f64>> {
        let values = self.expand(name, dim)?;
        if let Some((index, &value)) = values
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v > 0.0))
        {
            return Err(Error::NotPositive { name, index, value });
        }
        Ok(values)
    }

    /// Expands to `dim` values without checking them.
    fn expand(&self, name: &'static str, dim: usize) -> Result<Vec<f64>> {
        match self {
            PerParam::Scalar(v) => Ok(vec![*v; dim]),
            PerParam::Vector(v) if v.len() == dim => Ok(v.clone()),
            PerParam::Vector(v) => Err(Error::DimensionMismatch {
                name,
                expected: dim,
                found: v.len(),
            }),
        }
    }
}

/// Checks that a vector is non-empty and finite (an initial mean).
pub(crate) fn check_mean(name: &'static str, mean: &[f64]) -> Result<()> {
    if mean.is_empty() {
        return Err(Error::EmptyMean);
    }
    if let Some((index, &value)) = mean.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Error::NotFinite { name, index, value });
    }
    Ok(())
}

/// The largest population accepted (candidates per generation).
pub const MAX_POPULATION: usize = 1 << 20;

/// The largest number of f64 values a generation's candidates (population x dim), or a
/// covariance matrix (dim x dim), may hold: 2^27 values, 1 GiB.
pub const MAX_VALUES: usize = 1 << 27;

/// Checks population and dimension against [`MAX_POPULATION`] and [`MAX_VALUES`], so that
/// no setting makes the library attempt an allocation it cannot make. `square` adds the
/// check of a dim x dim matrix (full covariance, CMA-ES).
pub(crate) fn check_sizes(population: usize, dim: usize, square: bool) -> Result<()> {
    if population > MAX_POPULATION {
        return Err(Error::TooLarge {
            name: "population",
            value: population as u128,
            max: MAX_POPULATION as u128,
            hint: "lower the population N",
        });
    }
    let values = population as u128 * dim as u128;
    if values > MAX_VALUES as u128 {
        return Err(Error::TooLarge {
            name: "population x number of parameters",
            value: values,
            max: MAX_VALUES as u128,
            hint: "lower the population or the number of parameters",
        });
    }
    let square_values = dim as u128 * dim as u128;
    if square && square_values > MAX_VALUES as u128 {
        return Err(Error::TooLarge {
            name: "number of parameters squared (the covariance matrix)",
            value: square_values,
            max: MAX_VALUES as u128,
            hint: "use a diagonal method (ephe, pgpe) for this many parameters",
        });
    }
    Ok(())
}

/// Checks that a scalar is finite and strictly positive.
pub(crate) fn check_positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::NotPositive {
            name,
            index: 0,
            value,
        })
    }
}

/// The N candidate parameter vectors of one generation, stored row by row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidates {
    dim: usize,
    data: Vec<f64>,
}

impl Candidates {
    /// A matrix of `count` zero rows of length `dim`.
    pub fn zeros(count: usize, dim: usize) -> Self {
        Candidates {
            dim,
            data: vec![0.0; count * dim],
        }
    }

    /// True when the stored values form whole rows of a positive length (always so for
    /// candidates made by the library; checked for deserialised ones).
    pub fn is_well_formed(&self) -> bool {
        self.dim > 0 && self.data.len().is_multiple_of(self.dim)
    }

    /// Number of candidates.
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.dim).unwrap_or(0)
    }

    /// True when there is no candidate.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Length of each candidate.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Candidate `i` (panics when `i >= len()`, like slice indexing).
    pub fn get(&self, i: usize) -> &[f64] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// Candidate `i`, mutable.
    pub fn get_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// The candidates in order.
    pub fn iter(&self) -> std::slice::ChunksExact<'_, f64> {
        self.data.chunks_exact(self.dim.max(1))
    }

    /// The candidates in order, mutable.
    pub fn iter_mut(&mut self) -> std::slice::ChunksExactMut<'_, f64> {
        self.data.chunks_exact_mut(self.dim.max(1))
    }

    /// All values, candidate after candidate (row-major, `len() x dim()`).
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// All values, candidate after candidate, mutable.
    pub(crate) fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.data
    }

    /// Copies the candidates into one `Vec` per candidate.
    pub fn to_vecs(&self) -> Vec<Vec<f64>> {
        self.iter().map(<[f64]>::to_vec).collect()
    }
}
