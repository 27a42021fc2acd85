//! Detection timing on 16,384 points (run with `--release -- --ignored --nocapture`).
use std::time::Instant;

use _core::geometry::sampling::sample_surface;
use _core::geometry::TriMesh;
use _core::grasp::{detect, DetectParams, GraspCloud};
use _core::rng::Rng;

#[test]
#[ignore = "timing; run in release"]
fn detection_time_on_16k_points() {
    let mesh = TriMesh::cylinder(0.04, 0.08, 48).unwrap();
    let (p, n) = sample_surface(&mesh, 16_384, &mut Rng::new(5));
    let cloud = GraspCloud::new(p, n).unwrap();
    for voxel in [0.004, 0.0] {
        for n_interest in [1, 128] {
            let params = DetectParams { voxel, n_interest, ..Default::default() };
            detect(&cloud, None, &params).unwrap();
            let t = Instant::now();
            let reps = 5;
            let mut k = 0;
            for _ in 0..reps {
                k = detect(&cloud, None, &params).unwrap().len();
            }
            let ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
            eprintln!("voxel {voxel} m, {n_interest} interest points: {ms:.1} ms ({k} grasps)");
        }
    }
}
