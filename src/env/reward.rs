//! The reward interface: each kind turns what a step changed into one number.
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
    /// 1 when the grasp planned from the episode's observation (model-free path of
    /// [`crate::pipeline`]) holds the object in a physics trial, given at the episode's last
    /// step; 0 otherwise.
    Grasp,
    /// Change in the classifier's probability of the true object over the step (TANDEM-style).
    Recognition,
}

impl RewardKind {
    /// Every kind's name, as `parse` accepts it.
    pub const NAMES: [&'static str; 4] = ["coverage", "variance", "grasp", "recognition"];

    /// Parses a reward name.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "coverage" => Ok(Self::Coverage),
            "variance" => Ok(Self::Variance),
            "grasp" => Ok(Self::Grasp),
            "recognition" => Ok(Self::Recognition),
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
            Self::Grasp => "grasp",
            Self::Recognition => "recognition",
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
    /// The true object's class probability before and after the step.
    pub confidence: (f64, f64),
    /// Whether the episode's planned grasp held (set on the step that ends the episode).
    pub grasp_success: Option<bool>,
}

impl RewardKind {
    /// The reward for one step.
    pub fn reward(self, d: &StepDelta) -> f64 {
        match self {
            Self::Coverage => d.coverage.1 - d.coverage.0,
            Self::Variance => d.variance.0 - d.variance.1,
            Self::Grasp => f64::from(u8::from(d.grasp_success == Some(true))),
            Self::Recognition => d.confidence.1 - d.confidence.0,
        }
    }
}
