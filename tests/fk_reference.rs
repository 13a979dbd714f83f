//! Forward kinematics against an independent MuJoCo reference, and analytic
//! Jacobians against central finite differences.

use glam::DVec3;
use serde_json::Value;
use teleopd_kinematics::Kinematics;
use teleopd_tests::{SPECS, SplitMix64, data_path, load_spec, sample_pose};

const FK_TOL: f64 = 1e-6;

fn reference() -> Value {
    let text = std::fs::read_to_string(data_path("fk_reference.json")).expect("fk_reference.json");
    serde_json::from_str(&text).expect("fk_reference.json parses")
}

#[test]
fn reference_names_its_source() {
    let r = reference();
    let source = r["source"].as_str().expect("source field");
    assert!(source.contains("MuJoCo"), "{source}");
    let hands = r["hands"].as_object().expect("hands");
    for name in SPECS {
        assert!(hands.contains_key(name), "reference lacks {name}");
    }
}

#[test]
fn fk_matches_mujoco_reference() {
    let r = reference();
    let hands = r["hands"].as_object().expect("hands");
    let (mut checked, mut worst) = (0usize, 0.0f64);
    for (hand, poses) in hands {
        let spec = load_spec(hand);
        let kin = Kinematics::new(&spec);
        let mut frames = kin.frames();
        let poses = poses.as_array().expect("pose list");
        assert!(poses.len() >= 6, "{hand}: {} poses", poses.len());
        for pose in poses {
            let label = pose["pose"].as_str().unwrap_or("?");
            let joints = pose["joints"].as_object().expect("joints");
            // Every DoF of the spec is given, and nothing else.
            assert_eq!(joints.len(), spec.dofs.len(), "{hand}/{label}: joint count");
            let q: Vec<f64> = spec
                .dofs
                .iter()
                .map(|d| {
                    joints
                        .get(&d.name)
                        .and_then(Value::as_f64)
                        .unwrap_or_else(|| panic!("{hand}/{label}: no value for {}", d.name))
                })
                .collect();
            kin.forward(&q, &mut frames);
            let links = pose["links"].as_object().expect("links");
            assert!(!links.is_empty());
            for (link, xyz) in links {
                let l = spec
                    .link_index(link)
                    .unwrap_or_else(|| panic!("{hand}: reference link {link} not in spec"));
                let v: Vec<f64> = xyz
                    .as_array()
                    .expect("xyz")
                    .iter()
                    .map(|v| v.as_f64().expect("number"))
                    .collect();
                let want = DVec3::new(v[0], v[1], v[2]);
                let got = frames.position(l);
                let err = (got - want).length();
                worst = worst.max(err);
                assert!(
                    err <= FK_TOL,
                    "{hand}/{label}/{link}: teleopd {got:?} vs MuJoCo {want:?} (|err| = {err:e} m)"
                );
                checked += 1;
            }
        }
        // Every fingertip is in the reference (the points retargeting uses most).
        let first = poses[0]["links"].as_object().expect("links");
        for &t in &spec.named.tips {
            assert!(
                first.contains_key(&spec.links[t]),
                "{hand}: tip {} missing",
                spec.links[t]
            );
        }
    }
    assert!(checked > 100, "only {checked} link positions checked");
    eprintln!("FK reference: {checked} link positions, worst error {worst:e} m");
}

#[test]
fn jacobian_matches_central_differences() {
    const H: f64 = 1e-6;
    const TOL: f64 = 1e-7;
    for (s, name) in SPECS.iter().enumerate() {
        let spec = load_spec(name);
        let kin = Kinematics::new(&spec);
        let n = kin.dof_count();
        assert_eq!(n, spec.dofs.len());
        let mut frames = kin.frames();
        let mut fd = kin.frames();
        let mut jac = vec![DVec3::ZERO; n];
        let mut rng = SplitMix64(0x5EED_0000 + s as u64);
        let mut worst = 0.0f64;
        for pose in 0..8 {
            // Random poses; free the wrist too (FK takes every DoF).
            let mut q = sample_pose(&spec, &mut rng);
            for (i, d) in spec.dofs.iter().enumerate() {
                if d.locked.is_some() {
                    q[i] = rng.uniform(d.lower, d.upper);
                }
            }
            kin.forward(&q, &mut frames);
            for &tip in &spec.named.tips {
                // The tip origin and a point offset from it, rigidly attached.
                for local in [DVec3::ZERO, DVec3::new(0.004, -0.003, 0.006)] {
                    let p = frames.point(tip, local);
                    kin.point_jacobian(&frames, tip, p, &mut jac);
                    for d in 0..n {
                        let mut qp = q.clone();
                        qp[d] += H;
                        kin.forward(&qp, &mut fd);
                        let plus = fd.point(tip, local);
                        qp[d] -= 2.0 * H;
                        kin.forward(&qp, &mut fd);
                        let minus = fd.point(tip, local);
                        let num = (plus - minus) / (2.0 * H);
                        let err = (num - jac[d]).length();
                        worst = worst.max(err);
                        assert!(
                            err < TOL,
                            "{name} pose {pose} tip {} dof {}: analytic {:?} vs numeric {num:?}",
                            spec.links[tip],
                            spec.dofs[d].name,
                            jac[d]
                        );
                        // The sparsity mask agrees with the Jacobian.
                        if kin.dof_mask(tip) & (1 << d) == 0 {
                            assert_eq!(jac[d], DVec3::ZERO);
                        }
                    }
                }
            }
        }
        eprintln!("{name}: Jacobian worst |analytic - numeric| = {worst:e}");
    }
}
