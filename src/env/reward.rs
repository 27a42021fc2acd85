//! The reward interface. Each kind turns what a step changed into one number; later capabilities
//! (uGPIS variance, recognition confidence, grasp success) add variants here.
use crate::error::Result;
use crate::invalid_arg;

/// What the reward measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RewardKind {
    /// Increase in the share of the true surface within `coverage_radius` of some contact.
    Coverage,
    /// Reduction of the summed uGPIS variance over the grid, as a share of the episode's
    /// starting sum (uncertainty-driven exploration).
    Variance,
}

impl RewardKind {
    /// Every kind's name, as `parse` accepts it.
    pub const NAMES: [&'static str; 2] = ["coverage", "variance"];

    /// Parses a reward name.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "coverage" => Ok(Self::Coverage),
            "variance" => Ok(Self::Variance),
            _ => Err(invalid_arg!(
                "unknown reward {s:?}; valid: {}",
                Self::NAMES.map(|n| format!("{n:?}")).join(", ")
            )),
        }
    }

    /// The name `parse` maps to this kind.
    pub fn name(self) -> &'static str {
        match self {
            Self::Coverage => "coverage",
            Self::Variance => "variance",
        }
    }
}

/// What a step changed, for the reward to read.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepDelta {
    /// Coverage share before and after the step.
    pub coverage: (f64, f64),
    /// Remaining share of the summed grid variance before and after the step.
    pub variance: (f64, f64),
}

impl RewardKind {
    /// The reward for one step.
    pub fn reward(self, d: &StepDelta) -> f64 {
        match self {
            Self::Coverage => d.coverage.1 - d.coverage.0,
            Self::Variance => d.variance.0 - d.variance.1,
        }
    }
}
