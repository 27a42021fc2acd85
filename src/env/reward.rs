//! The reward: a weighted sum of terms, each turning what a step changed into one number.
//!
//! A single kind (`"coverage"`) is the sum with one term of weight 1. Every term's per-episode sum
//! is stated with it, so that what an agent maximises is plain: the optimum of each default is to
//! explore well, never to avoid touching (docs/agents.md measures this).
use crate::error::Result;
use crate::invalid_arg;

/// One term of the reward.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RewardKind {
    /// Increase in the share of the true surface within `coverage_radius` of some contact.
    /// Episode sum: the final coverage, in [0, 1].
    Coverage,
    /// Information gain: the drop of the summed variance over the reachable cells of the
    /// variance grid, as a share of their prior sum. ≥ 0 per step; episode sum in [0, 1].
    Variance,
    /// 1 when the grasp planned from the episode's observation holds the object in a physics
    /// trial, given at the episode's last step; 0 otherwise. Episode sum: 0 or 1.
    Grasp,
    /// Change in the classifier's probability of the true object over the step (TANDEM-style).
    /// Episode sum: final probability − 1/K.
    Recognition,
    /// Change in the log-probability of the true object (the reduction of the classifier's
    /// cross-entropy), the log floored at ln 1e-4. Episode sum: ln p_T − ln(1/K).
    LogRecognition,
    /// 1 at the episode's last step when the classifier's most probable object is the true one
    /// (strictly: a tie, such as the uniform start, is not a recognition). Episode sum: 0 or 1.
    Correct,
    /// −1 per step (a touch's cost; with a weight w, −w per touch). It changes what is optimal
    /// only when an episode can end early (`confidence_threshold`). Episode sum: −touches.
    TouchCost,
}

impl RewardKind {
    /// Every kind's name, as `parse` accepts it.
    pub const NAMES: [&'static str; 7] =
        ["coverage", "variance", "grasp", "recognition", "log_recognition", "correct", "touch_cost"];

    /// Parses a reward name.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "coverage" => Ok(Self::Coverage),
            "variance" => Ok(Self::Variance),
            "grasp" => Ok(Self::Grasp),
            "recognition" => Ok(Self::Recognition),
            "log_recognition" => Ok(Self::LogRecognition),
            "correct" => Ok(Self::Correct),
            "touch_cost" => Ok(Self::TouchCost),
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
            Self::LogRecognition => "log_recognition",
            Self::Correct => "correct",
            Self::TouchCost => "touch_cost",
        }
    }

    /// Whether the term reads the classifier's probabilities.
    pub fn needs_classifier(self) -> bool {
        matches!(self, Self::Recognition | Self::LogRecognition | Self::Correct)
    }

    /// The term's value for one step.
    pub fn value(self, d: &StepDelta) -> f64 {
        match self {
            Self::Coverage => d.coverage.1 - d.coverage.0,
            Self::Variance => d.variance.0 - d.variance.1,
            Self::Grasp => f64::from(u8::from(d.grasp_success == Some(true))),
            Self::Recognition => d.confidence.1 - d.confidence.0,
            Self::LogRecognition => floored_ln(d.confidence.1) - floored_ln(d.confidence.0),
            Self::Correct => f64::from(u8::from(d.last && d.correct)),
            Self::TouchCost => -1.0,
        }
    }
}

/// The log floor of [`RewardKind::LogRecognition`]: one confidently wrong episode must not
/// outweigh thousands of right ones.
pub const LOG_FLOOR: f64 = 1e-4;

fn floored_ln(p: f64) -> f64 {
    p.max(LOG_FLOOR).ln()
}

/// A weighted sum of reward terms (each kind at most once, weights finite).
#[derive(Clone, Debug, PartialEq)]
pub struct RewardSpec {
    terms: Vec<(RewardKind, f64)>,
}

impl RewardSpec {
    /// One term of weight 1.
    pub fn single(kind: RewardKind) -> Self {
        Self { terms: vec![(kind, 1.0)] }
    }

    /// Terms with weights; names as [`RewardKind::parse`] takes them. At least one term, each
    /// once, every weight finite (0 keeps a term's bookkeeping, e.g. the classifier, at no reward).
    pub fn weighted(terms: &[(&str, f64)]) -> Result<Self> {
        if terms.is_empty() {
            return Err(invalid_arg!(
                "a reward needs at least one term; valid: {}",
                RewardKind::NAMES.map(|n| format!("{n:?}")).join(", ")
            ));
        }
        let mut out: Vec<(RewardKind, f64)> = Vec::with_capacity(terms.len());
        for &(name, w) in terms {
            let kind = RewardKind::parse(name)?;
            crate::ensure_arg!(w.is_finite(), "the weight of reward {name:?} must be finite, got {w}");
            crate::ensure_arg!(
                out.iter().all(|(k, _)| *k != kind),
                "reward {name:?} is given twice; give each term once"
            );
            out.push((kind, w));
        }
        Ok(Self { terms: out })
    }

    /// The terms and their weights.
    pub fn terms(&self) -> &[(RewardKind, f64)] {
        &self.terms
    }

    /// Whether `kind` is one of the terms (whatever its weight).
    pub fn has(&self, kind: RewardKind) -> bool {
        self.terms.iter().any(|(k, _)| *k == kind)
    }

    /// Whether any term reads the classifier.
    pub fn needs_classifier(&self) -> bool {
        self.terms.iter().any(|(k, _)| k.needs_classifier())
    }

    /// The reward for one step: `Σ wᵢ termᵢ`.
    pub fn reward(&self, d: &StepDelta) -> f64 {
        self.terms.iter().map(|(k, w)| w * k.value(d)).sum()
    }

    /// `"name"` for one unit term, else `"name*w+name*w"` (for messages and `repr`).
    pub fn describe(&self) -> String {
        if let [(k, w)] = self.terms[..] {
            if w == 1.0 {
                return k.name().to_string();
            }
        }
        self.terms.iter().map(|(k, w)| format!("{}*{w}", k.name())).collect::<Vec<_>>().join("+")
    }
}

impl From<RewardKind> for RewardSpec {
    fn from(kind: RewardKind) -> Self {
        Self::single(kind)
    }
}

/// What a step changed, for the reward to read.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepDelta {
    /// Coverage share before and after the step.
    pub coverage: (f64, f64),
    /// Remaining share of the reachable grid variance before and after the step.
    pub variance: (f64, f64),
    /// The true object's class probability before and after the step.
    pub confidence: (f64, f64),
    /// Whether the episode's planned grasp held (set on the step that ends the episode).
    pub grasp_success: Option<bool>,
    /// Whether the classifier's most probable object is the true one after the step.
    pub correct: bool,
    /// Whether this step ends the episode.
    pub last: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighted_terms_add_up() {
        let spec =
            RewardSpec::weighted(&[("recognition", 2.0), ("correct", 1.0), ("touch_cost", 0.01)]).unwrap();
        let d = StepDelta { confidence: (0.1, 0.3), correct: true, last: true, ..Default::default() };
        assert!((spec.reward(&d) - (2.0 * 0.2 + 1.0 - 0.01)).abs() < 1e-12);
        let mid = StepDelta { last: false, ..d };
        assert!((spec.reward(&mid) - (0.4 - 0.01)).abs() < 1e-12);
        assert!(spec.needs_classifier());
        assert_eq!(spec.describe(), "recognition*2+correct*1+touch_cost*0.01");
        let log =
            RewardKind::LogRecognition.value(&StepDelta { confidence: (0.0, 0.5), ..Default::default() });
        assert!((log - (0.5f64.ln() - 1e-4f64.ln())).abs() < 1e-12);
    }

    #[test]
    fn bad_specs_name_what_is_valid() {
        let e = RewardSpec::weighted(&[("recogniton", 1.0)]).unwrap_err().to_string();
        assert!(e.contains("\"recognition\"") && e.contains("\"touch_cost\""), "{e}");
        assert!(RewardSpec::weighted(&[]).unwrap_err().to_string().contains("at least one"));
        assert!(RewardSpec::weighted(&[("grasp", f64::NAN)]).unwrap_err().to_string().contains("finite"));
        assert!(RewardSpec::weighted(&[("grasp", 1.0), ("grasp", 2.0)])
            .unwrap_err()
            .to_string()
            .contains("twice"));
    }
}
