//! The observation: one flat dictionary of float32 arrays (SB3 takes no nested spaces), built by
//! [`ObservationLayout`] so that later capabilities add keys in one place.
//!
//! **Frame and scaling.** Positions are in the world frame relative to the workspace centre and
//! divided by the workspace radius R, so they lie in [-1, 1]; normals are unit vectors in the world
//! frame. Unused rows of `points` and `normals` are zero and have `mask` 0.
use crate::sim::Contact;
use nalgebra::Point3;

/// The keys an observation can hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObservationKey {
    /// `(N_max, 3)` contact points, scaled.
    Points,
    /// `(N_max, 3)` unit contact normals.
    Normals,
    /// `(N_max,)` 1 for a filled row of `points`/`normals`, else 0.
    Mask,
    /// `(3,)` probe centre, scaled.
    Probe,
    /// `(1,)` share of the touch budget used.
    Budget,
    /// `(G, G, G)` uGPIS posterior variance over the workspace cube, divided by its prior.
    Variance,
    /// `(C,)` the classifier's current probability of each of its C support-set classes (the
    /// belief the recognition reward is computed from), in the classifier's class order.
    Probabilities,
}

impl ObservationKey {
    /// The dictionary key.
    pub fn name(self) -> &'static str {
        match self {
            Self::Points => "points",
            Self::Normals => "normals",
            Self::Mask => "mask",
            Self::Probe => "probe",
            Self::Budget => "budget",
            Self::Variance => "variance",
            Self::Probabilities => "probabilities",
        }
    }
}

/// One key's space: shape and bounds of a `Box`.
#[derive(Clone, Debug, PartialEq)]
pub struct KeySpec {
    /// The key.
    pub key: ObservationKey,
    /// Array shape.
    pub shape: Vec<usize>,
    /// Lower bound of every entry.
    pub low: f32,
    /// Upper bound of every entry.
    pub high: f32,
}

/// An observation: each key's flat, row-major float32 data, in layout order.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// (key, data) pairs.
    pub entries: Vec<(ObservationKey, Vec<f32>)>,
}

impl Observation {
    /// The data of `key`, if present.
    pub fn get(&self, key: ObservationKey) -> Option<&[f32]> {
        self.entries.iter().find(|(k, _)| *k == key).map(|(_, v)| v.as_slice())
    }
}

/// What the observation is built from.
pub struct ObservationInput<'a> {
    /// The observed contacts (at most `n_max`).
    pub contacts: &'a [Contact],
    /// The probe centre (world).
    pub probe: Point3<f64>,
    /// Touches used and the budget.
    pub touches: (usize, usize),
    /// Workspace centre and radius.
    pub workspace: (Point3<f64>, f64),
    /// The variance grid, when observed.
    pub variance: Option<Vec<f32>>,
    /// The classifier's probabilities, when observed.
    pub probabilities: Option<&'a [f32]>,
}

/// The keys an env observes and how to fill them.
#[derive(Clone, Debug)]
pub struct ObservationLayout {
    specs: Vec<KeySpec>,
    n_max: usize,
}

impl ObservationLayout {
    /// The layout with the buffer size `n_max`, a `g`³ variance grid when `variance` is given,
    /// and the probabilities of `classes` classes when that is given.
    pub fn new(n_max: usize, variance: Option<usize>, classes: Option<usize>) -> Self {
        let spec = |key, shape: Vec<usize>, low, high| KeySpec { key, shape, low, high };
        let mut specs = vec![
            spec(ObservationKey::Points, vec![n_max, 3], -1.0, 1.0),
            spec(ObservationKey::Normals, vec![n_max, 3], -1.0, 1.0),
            spec(ObservationKey::Mask, vec![n_max], 0.0, 1.0),
            spec(ObservationKey::Probe, vec![3], -1.0, 1.0),
            spec(ObservationKey::Budget, vec![1], 0.0, 1.0),
        ];
        if let Some(g) = variance {
            specs.push(spec(ObservationKey::Variance, vec![g, g, g], 0.0, 1.0));
        }
        if let Some(c) = classes {
            specs.push(spec(ObservationKey::Probabilities, vec![c], 0.0, 1.0));
        }
        Self { specs, n_max }
    }

    /// The spaces, in order.
    pub fn specs(&self) -> &[KeySpec] {
        &self.specs
    }

    /// Fills every key from `input`.
    pub fn build(&self, input: &ObservationInput) -> Observation {
        let (centre, radius) = input.workspace;
        let scaled = |p: &Point3<f64>| ((p - centre) / radius).map(|c| c.clamp(-1.0, 1.0) as f32);
        let entries = self
            .specs
            .iter()
            .map(|s| {
                let data = match s.key {
                    ObservationKey::Points => {
                        let mut v = vec![0.0; self.n_max * 3];
                        for (row, c) in v.chunks_exact_mut(3).zip(input.contacts) {
                            row.copy_from_slice(scaled(&c.point).as_slice());
                        }
                        v
                    }
                    ObservationKey::Normals => {
                        let mut v = vec![0.0; self.n_max * 3];
                        for (row, c) in v.chunks_exact_mut(3).zip(input.contacts) {
                            row.copy_from_slice(c.normal.map(|x| x.clamp(-1.0, 1.0) as f32).as_slice());
                        }
                        v
                    }
                    ObservationKey::Mask => {
                        let mut v = vec![0.0; self.n_max];
                        v[..input.contacts.len().min(self.n_max)].fill(1.0);
                        v
                    }
                    ObservationKey::Probe => scaled(&input.probe).as_slice().to_vec(),
                    ObservationKey::Budget => {
                        vec![(input.touches.0 as f64 / input.touches.1 as f64).min(1.0) as f32]
                    }
                    ObservationKey::Variance => {
                        input.variance.clone().expect("the layout has a variance key only when observed")
                    }
                    ObservationKey::Probabilities => input
                        .probabilities
                        .expect("the layout has a probabilities key only when observed")
                        .to_vec(),
                };
                (s.key, data)
            })
            .collect();
        Observation { entries }
    }
}
