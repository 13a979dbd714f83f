use super::*;
use std::path::Path;
use teleopd_hand_spec::HandSpec;

/// A three-link planar finger with a mimic distal joint and a yawed base.
const FINGER: &str = r#"
[hand]
name = "finger"
family = "toy"
side = "right"
base_link = "base"
[defaults]
max_velocity = 1.0
max_acceleration = 1.0
[[joint]]
name = "yaw"
parent = "base"
child = "knuckle"
xyz = [0.01, 0.0, 0.1]
rpy = [0.0, 0.0, 0.3]
axis = [0, 0, 1]
lower = -1
upper = 1
[[joint]]
name = "mcp"
parent = "knuckle"
child = "proximal"
axis = [1, 0, 0]
lower = -1
upper = 2
[[joint]]
name = "pip"
parent = "proximal"
child = "middle"
xyz = [0, 0, 0.04]
axis = [1, 0, 0]
lower = 0
upper = 2
[[joint]]
name = "dip"
parent = "middle"
child = "distal"
xyz = [0, 0, 0.025]
axis = [1, 0, 0]
lower = 0
upper = 2
mimic = { joint = "pip", multiplier = 0.7, offset = 0.05 }
[[joint]]
name = "tipj"
type = "fixed"
parent = "distal"
child = "tip"
xyz = [0, 0, 0.02]
[links]
palm = "base"
tips = ["tip"]
[retarget]
scaling = 1.0
[retarget.vector]
pairs = [{ origin = "base", task = "tip", human = [0, 8] }]
[retarget.dexpilot]
[retarget.position]
targets = [{ link = "tip", human = 8, weight = 1.0 }]
"#;

fn finger() -> (HandSpec, Kinematics) {
    let s = HandSpec::parse(FINGER, Path::new("finger.toml")).unwrap();
    let k = Kinematics::new(&s);
    (s, k)
}

/// Closed form of the toy finger, written independently of the tree walk.
fn tip_closed_form(q: &[f64]) -> DVec3 {
    let (yaw, mcp, pip) = (q[0], q[1], q[2]);
    let dip = 0.7 * pip + 0.05;
    // In the knuckle plane (rotated about z by 0.3 + yaw), flexion about x: z forward, -y down.
    let a1 = mcp;
    let a2 = mcp + pip;
    let a3 = a2 + dip;
    let y = -(0.04 * a1.sin() + 0.025 * a2.sin() + 0.02 * a3.sin());
    let z = 0.04 * a1.cos() + 0.025 * a2.cos() + 0.02 * a3.cos();
    let local = DVec3::new(0.0, y, z);
    DVec3::new(0.01, 0.0, 0.1) + DMat3::from_rotation_z(0.3 + yaw) * local
}

#[test]
fn forward_matches_closed_form() {
    let (s, k) = finger();
    let tip = s.link_index("tip").unwrap();
    let mut f = k.frames();
    for q in [
        [0.0, 0.0, 0.0],
        [0.4, 1.2, 0.7],
        [-0.9, -0.5, 1.9],
        [0.1, 2.0, 0.0],
    ] {
        k.forward(&q, &mut f);
        let d = (f.position(tip) - tip_closed_form(&q)).length();
        assert!(d < 1e-12, "q={q:?} err={d}");
    }
}

#[test]
fn jacobian_matches_finite_differences() {
    let (s, k) = finger();
    let tip = s.link_index("tip").unwrap();
    let mut f = k.frames();
    let q = [0.3, 0.8, 1.1];
    k.forward(&q, &mut f);
    let local = DVec3::new(0.001, -0.002, 0.003);
    let p = f.point(tip, local);
    let mut jac = [DVec3::ZERO; 3];
    k.point_jacobian(&f, tip, p, &mut jac);
    for d in 0..3 {
        let h = 1e-6;
        let mut qp = q;
        qp[d] += h;
        let mut qm = q;
        qm[d] -= h;
        k.forward(&qp, &mut f);
        let a = f.point(tip, local);
        k.forward(&qm, &mut f);
        let b = f.point(tip, local);
        let fd = (a - b) / (2.0 * h);
        assert!((fd - jac[d]).length() < 1e-8, "dof {d}: {fd} vs {}", jac[d]);
    }
}
