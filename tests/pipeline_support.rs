//! The framework path of the grasp reward (`GraspSource::Model`): recognition against the
//! support set, and the env refusing to start it without one.
mod common;

use std::path::Path;
use std::sync::Arc;

use _core::env::assets::ycb_assets;
use _core::env::{ExploreConfig, ExploreEnv, RewardKind};
use _core::geometry::sampling::sample_surface;
use _core::pipeline::{GraspPlanParams, GraspSource};
use _core::recognition::classifier::TriangleNet;
use _core::recognition::support::{Selection, SupportSet};
use _core::rng::Rng;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

fn net() -> Arc<TriangleNet> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("env/fistd/recognition/triangle_net.safetensors");
    Arc::new(TriangleNet::load(&p).unwrap())
}

#[test]
fn model_grasp_source_needs_a_support_set() {
    let assets = ycb_assets(&common::ycb(), "025_mug", 0.01).unwrap();
    let grasp = GraspPlanParams { source: GraspSource::Model, ..Default::default() };
    let config = ExploreConfig {
        reward: RewardKind::Grasp.into(),
        observe_variance: false,
        grasp,
        ..Default::default()
    };
    let mut env = ExploreEnv::new(config, vec![assets]).unwrap();
    let err = env.reset(0, 0).unwrap_err().to_string();
    assert!(err.contains("support set"), "{err}");
}

#[test]
fn support_set_names_a_missing_class_and_recognises_a_posed_model() {
    let lib = common::ycb();
    let net = net();
    let mut models: Vec<_> = net.classes().iter().map(|id| Arc::new(lib.load(id).unwrap())).collect();
    let missing = models.pop().unwrap();
    let err = SupportSet::new(net.clone(), models.clone()).unwrap_err().to_string();
    assert!(err.contains(&missing.name), "{err}");
    models.push(missing);
    let support = SupportSet::new(net, models).unwrap();
    // 400 surface samples of the drill at a known pose: recognised, with that pose.
    let drill = lib.load("035_power_drill").unwrap();
    let pose = Isometry3::from_parts(
        Vector3::new(0.01, -0.02, 0.03).into(),
        UnitQuaternion::from_euler_angles(0.4, -0.7, 1.9),
    );
    let (p, n) = sample_surface(&drill.mesh, 400, &mut Rng::new(5));
    let (wp, wn): (Vec<_>, Vec<_>) = p.iter().zip(&n).map(|(p, n)| (pose * p, pose * n)).unzip();
    let rec = support.recognize(&wp, &wn, 0).unwrap();
    assert_eq!(rec.object_id, "035_power_drill");
    assert!(rec.accepted, "loss {}", rec.loss);
    // The registration maps the world back to the object frame: the pose's translation is where
    // the model's origin lands, within a few millimetres.
    let origin =
        _core::recognition::support::model_to_world(&rec.transform, &[nalgebra::Point3::origin()], &[]).0[0];
    assert!((origin.coords - pose.translation.vector).norm() < 5e-3, "{origin:?}");
    // The posterior rule on the same dense cloud: the same object, the same registration.
    let post = support.recognize_by(&wp, &wn, 0, Selection::POSTERIOR).unwrap();
    assert_eq!((post.object_id.as_str(), post.loss), ("035_power_drill", rec.loss));
    // A sparse cloud: with σ huge the fit is uninformative and the posterior picks the
    // classifier's most probable candidate; with σ tiny it picks the lowest loss.
    let few = |v: &[nalgebra::Point3<f64>]| v.iter().step_by(40).copied().collect::<Vec<_>>();
    let few_n: Vec<_> = wn.iter().step_by(40).copied().collect();
    let (sp, sn) = (few(&wp), few_n);
    let by_loss = support.recognize(&sp, &sn, 0).unwrap();
    let flat = support.recognize_by(&sp, &sn, 0, Selection::Posterior { sigma: 1e3 }).unwrap();
    assert_eq!(flat.class, flat.candidates[0].0);
    let sharp = support.recognize_by(&sp, &sn, 0, Selection::Posterior { sigma: 1e-9 }).unwrap();
    assert_eq!((sharp.class, sharp.loss), (by_loss.class, by_loss.loss));
}

#[test]
fn recognition_rules_parse_by_name_and_name_the_valid_ones() {
    for name in ["lowest_loss", "posterior"] {
        assert_eq!(Selection::parse(name).unwrap().name(), name);
    }
    let err = Selection::parse("best").unwrap_err().to_string();
    assert!(err.contains("lowest_loss") && err.contains("posterior"), "{err}");
}
