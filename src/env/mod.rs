//! The tactile exploration environment without Python: configuration, episode state, actions,
//! observations and rewards. `env/fistd` wraps [`ExploreEnv`] as a Gymnasium env.
pub mod action;
pub mod assets;
pub mod batch;
pub mod config;
pub mod contact_buffer;
pub mod coverage;
pub mod episode;
pub mod observation;
pub mod reward;
pub mod sensor_noise;
pub mod variance;

pub use batch::{ExploreBatch, SlotCommand, SlotOutcome};
pub use config::{ActionMode, ExploreConfig};
pub use episode::{ExploreEnv, RecognitionView, StepOutcome};
pub use observation::{Observation, ObservationKey};
pub use reward::{RewardKind, RewardSpec};
pub use sensor_noise::SensorNoise;
