//! Forward kinematics and analytic Jacobians of a hand spec's kinematic tree.
//!
//! [`Kinematics`] is compiled once from a [`HandSpec`]; [`Kinematics::forward`]
//! fills a reusable [`Frames`] workspace with every link's pose in the base
//! frame, and [`Kinematics::point_jacobian`] gives ∂p/∂q for a point fixed to a
//! link. Mimic joints are folded into their driving DoF (chain rule), so callers
//! only ever see independent DoFs. Nothing here allocates after construction.

use glam::{DMat3, DVec3};
use teleopd_hand_spec::{Drive, HandSpec, JointKind};

pub use teleopd_hand_spec::MAX_DOF;

/// Rotation for URDF-style fixed-axis roll, pitch, yaw: Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn rpy_matrix(rpy: [f64; 3]) -> DMat3 {
    DMat3::from_rotation_z(rpy[2]) * DMat3::from_rotation_y(rpy[1]) * DMat3::from_rotation_x(rpy[0])
}

#[derive(Debug, Clone, Copy)]
struct Link {
    parent: usize,
    origin_rot: DMat3,
    origin_pos: DVec3,
    /// Revolute joint between parent and this link: (axis in the link frame, drive).
    joint: Option<(DVec3, Drive)>,
}

/// A point's sensitivity to one DoF.
#[derive(Debug, Clone, Copy)]
struct Ancestor {
    /// Link whose joint moves the point.
    link: usize,
    dof: usize,
    multiplier: f64,
}

#[derive(Debug, Clone)]
pub struct Kinematics {
    /// In topological order; index = link index of the spec.
    links: Vec<Link>,
    order: Vec<usize>,
    /// Per link: the revolute joints on its path to the base.
    ancestors: Vec<Vec<Ancestor>>,
    /// Per link: bit d set when DoF d moves it.
    masks: Vec<u64>,
    n_dof: usize,
}

/// Link poses in the base frame, for one configuration.
#[derive(Debug, Clone)]
pub struct Frames {
    pub rot: Vec<DMat3>,
    pub pos: Vec<DVec3>,
    /// World axis of each link's joint (zero for fixed/base).
    axis: Vec<DVec3>,
}

impl Frames {
    pub fn position(&self, link: usize) -> DVec3 {
        self.pos[link]
    }

    /// A point given in `link`'s frame, expressed in the base frame.
    pub fn point(&self, link: usize, local: DVec3) -> DVec3 {
        self.pos[link] + self.rot[link] * local
    }
}

impl Kinematics {
    pub fn new(spec: &HandSpec) -> Self {
        let n = spec.links.len();
        let mut links = vec![
            Link {
                parent: usize::MAX,
                origin_rot: DMat3::IDENTITY,
                origin_pos: DVec3::ZERO,
                joint: None,
            };
            n
        ];
        let mut order = vec![spec.base_link];
        for j in &spec.joints {
            links[j.child] = Link {
                parent: j.parent,
                origin_rot: rpy_matrix(j.rpy),
                origin_pos: DVec3::from_array(j.xyz),
                joint: match j.kind {
                    JointKind::Revolute => Some((DVec3::from_array(j.axis), j.drive)),
                    JointKind::Fixed => None,
                },
            };
            order.push(j.child);
        }
        let mut ancestors = vec![Vec::new(); n];
        for &l in &order {
            let mut list = if l == spec.base_link {
                Vec::new()
            } else {
                ancestors[links[l].parent].clone()
            };
            if let Some((_, drive)) = links[l].joint {
                match drive {
                    Drive::Dof(dof) => list.push(Ancestor {
                        link: l,
                        dof,
                        multiplier: 1.0,
                    }),
                    Drive::Mimic {
                        dof, multiplier, ..
                    } => list.push(Ancestor {
                        link: l,
                        dof,
                        multiplier,
                    }),
                    Drive::None => {}
                }
            }
            ancestors[l] = list;
        }
        let masks = ancestors
            .iter()
            .map(|a| a.iter().fold(0u64, |m, x| m | (1 << x.dof)))
            .collect();
        Self {
            links,
            order,
            ancestors,
            masks,
            n_dof: spec.dofs.len(),
        }
    }

    pub fn dof_count(&self) -> usize {
        self.n_dof
    }

    pub fn link_count(&self) -> usize {
        self.links.len()
    }

    pub fn frames(&self) -> Frames {
        let n = self.links.len();
        Frames {
            rot: vec![DMat3::IDENTITY; n],
            pos: vec![DVec3::ZERO; n],
            axis: vec![DVec3::ZERO; n],
        }
    }

    /// Joint angle of a link's joint for DoF values `q`.
    fn angle(drive: Drive, q: &[f64]) -> f64 {
        match drive {
            Drive::Dof(d) => q[d],
            Drive::Mimic {
                dof,
                multiplier,
                offset,
            } => multiplier * q[dof] + offset,
            Drive::None => 0.0,
        }
    }

    /// Pose of every link for DoF values `q` (length = DoF count).
    pub fn forward(&self, q: &[f64], out: &mut Frames) {
        debug_assert_eq!(q.len(), self.n_dof);
        for &l in &self.order {
            let link = &self.links[l];
            if link.parent == usize::MAX {
                out.rot[l] = DMat3::IDENTITY;
                out.pos[l] = DVec3::ZERO;
                out.axis[l] = DVec3::ZERO;
                continue;
            }
            let (pr, pp) = (out.rot[link.parent], out.pos[link.parent]);
            let base = pr * link.origin_rot;
            out.pos[l] = pp + pr * link.origin_pos;
            match link.joint {
                Some((axis, drive)) => {
                    let a = Self::angle(drive, q);
                    out.rot[l] = base * DMat3::from_axis_angle(axis, a);
                    out.axis[l] = base * axis;
                }
                None => {
                    out.rot[l] = base;
                    out.axis[l] = DVec3::ZERO;
                }
            }
        }
    }

    /// ∂p/∂q for the base-frame point `p` rigidly attached to `link`;
    /// `out[d]` receives the column for DoF d (all DoFs are written).
    pub fn point_jacobian(&self, frames: &Frames, link: usize, p: DVec3, out: &mut [DVec3]) {
        for c in out.iter_mut().take(self.n_dof) {
            *c = DVec3::ZERO;
        }
        self.add_point_jacobian(frames, link, p, 1.0, out);
    }

    /// `out[d] += scale · ∂p/∂q_d`, the accumulating form used to build
    /// differences of points without temporaries.
    pub fn add_point_jacobian(
        &self,
        frames: &Frames,
        link: usize,
        p: DVec3,
        scale: f64,
        out: &mut [DVec3],
    ) {
        for a in &self.ancestors[link] {
            let w = frames.axis[a.link];
            out[a.dof] += (scale * a.multiplier) * w.cross(p - frames.pos[a.link]);
        }
    }

    /// Bit set of the DoFs that move `link` (bit d = DoF d), for sparsity-aware callers.
    pub fn dof_mask(&self, link: usize) -> u64 {
        self.masks[link]
    }
}

#[cfg(test)]
mod tests;
