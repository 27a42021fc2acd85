//! Triangle-Net inference from safetensors: the forward pass against a hand computation, the
//! incremental state against the batch path, and clear errors for bad files.
use std::collections::HashMap;
use std::sync::Arc;

use _core::recognition::classifier::{softmax, IncrementalClassifier, TriangleNet};
use _core::recognition::descriptor::{descriptors, sample_triplets};
use _core::rng::Rng;
use nalgebra::{Point3, Vector3};
use safetensors::tensor::TensorView;
use safetensors::Dtype;

fn bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// mlp: 24 -> 3, head: 3 -> 2, random weights; returns (file bytes, weights).
type Tiny = (Vec<u8>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

fn tiny(rng: &mut Rng, classes: &str) -> Tiny {
    let mut r = |n: usize| (0..n).map(|_| rng.normal() as f32).collect::<Vec<f32>>();
    let (w0, b0, w1, b1) = (r(3 * 24), r(3), r(2 * 3), r(2));
    let (bw0, bb0, bw1, bb1) = (bytes(&w0), bytes(&b0), bytes(&w1), bytes(&b1));
    let t = vec![
        ("mlp.0.weight", TensorView::new(Dtype::F32, vec![3, 24], &bw0).unwrap()),
        ("mlp.0.bias", TensorView::new(Dtype::F32, vec![3], &bb0).unwrap()),
        ("head.0.weight", TensorView::new(Dtype::F32, vec![2, 3], &bw1).unwrap()),
        ("head.0.bias", TensorView::new(Dtype::F32, vec![2], &bb1).unwrap()),
    ];
    let meta = HashMap::from([
        ("format".to_string(), "fistd-trianglenet-1".to_string()),
        ("classes".to_string(), classes.to_string()),
        ("triplets_per_point".to_string(), "2".to_string()),
        ("scale_invariant".to_string(), "0".to_string()),
    ]);
    (safetensors::serialize(t, Some(meta)).unwrap(), w0, b0, w1, b1)
}

fn cloud(rng: &mut Rng, n: usize) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let p = (0..n).map(|_| Point3::from(rng.in_ball(0.1))).collect();
    let q = (0..n).map(|_| rng.on_sphere()).collect();
    (p, q)
}

#[test]
fn forward_pass_matches_a_hand_computation() {
    let mut rng = Rng::new(1);
    let (file, w0, b0, w1, b1) = tiny(&mut rng, "a\nb");
    let net = TriangleNet::from_bytes(&file).unwrap();
    assert_eq!(net.classes(), ["a", "b"]);
    let (p, n) = cloud(&mut rng, 40);
    let t = sample_triplets(0, 40, 2, &mut rng);
    let d = descriptors(&p, &n, &t, false).unwrap();
    let mut pooled = [f32::NEG_INFINITY; 3];
    for row in d.chunks(24) {
        for o in 0..3 {
            let y: f32 = b0[o] + (0..24).map(|i| w0[o * 24 + i] * row[i]).sum::<f32>();
            pooled[o] = pooled[o].max(y.max(0.0));
        }
    }
    let want: Vec<f32> =
        (0..2).map(|o| b1[o] + (0..3).map(|i| w1[o * 3 + i] * pooled[i]).sum::<f32>()).collect();
    let got = net.logits_from_descriptors(&d).unwrap();
    for (a, b) in got.iter().zip(&want) {
        assert!((a - b).abs() < 1e-5, "{got:?} vs {want:?}");
    }
}

#[test]
fn incremental_equals_batch_on_one_add_and_pools_monotonically() {
    let mut rng = Rng::new(2);
    let (file, ..) = tiny(&mut rng, "a\nb");
    let net = Arc::new(TriangleNet::from_bytes(&file).unwrap());
    let (p, n) = cloud(&mut rng, 64);
    let mut inc = IncrementalClassifier::new(net.clone(), 9);
    assert_eq!(inc.probabilities(), vec![0.5, 0.5]);
    inc.add(&p, &n).unwrap();
    let batch = net.classify(&p, &n, 9).unwrap();
    assert!(inc.probabilities().iter().zip(&batch).all(|(a, b)| (a - b).abs() < 1e-6));
    // Touch by touch: the result is the head applied to the max over all triplets drawn so far.
    let mut inc = IncrementalClassifier::new(net.clone(), 3);
    let mut r2 = Rng::new(3);
    let mut all = Vec::new();
    let mut described = 0;
    for s in (0..64).step_by(5) {
        let e = (s + 5).min(64);
        inc.add(&p[s..e], &n[s..e]).unwrap();
        if e >= 3 {
            all.extend(sample_triplets(described, e, 2, &mut r2));
            described = e;
        }
    }
    let d = descriptors(&p, &n, &all, false).unwrap();
    let want = softmax(&net.logits_from_descriptors(&d).unwrap());
    assert!(inc.probabilities().iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-6));
}

#[test]
fn bad_files_give_clear_errors() {
    let mut rng = Rng::new(3);
    let (file, ..) = tiny(&mut rng, "only-one-class");
    let e = TriangleNet::from_bytes(&file).unwrap_err().to_string();
    assert!(e.contains("2 outputs for 1 classes"), "{e}");
    let e = TriangleNet::from_bytes(b"not a safetensors file").unwrap_err().to_string();
    assert!(e.contains("invalid Triangle-Net weights"), "{e}");
    let e = TriangleNet::load(std::path::Path::new("/nonexistent.safetensors")).unwrap_err().to_string();
    assert!(e.contains("cannot read"), "{e}");
}
