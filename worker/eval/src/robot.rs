//! The robot model: a URDF read with urdf-rs into the seven links and six joints the
//! simulator needs.
//!
//! Any URDF works if it has revolute joints named as in [`JOINT_NAMES`], both hips on one
//! root link (the torso), a `<box>` collision shape and a positive mass on every link of
//! the chain, and limits (lower < upper, effort > 0) on every joint. Joint origins must not
//! rotate (`rpy="0 0 0"`): the robot is planar. Other links and joints are ignored.

use neatwalk_shared::biped::JOINT_NAMES;

/// The built-in robot (`assets/biped.urdf`).
pub const BUILTIN_URDF: &str = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/biped.urdf"));

/// One rigid link. Its frame is at the joint that carries it (the torso: its centre).
#[derive(Debug, Clone, PartialEq)]
pub struct LinkModel {
    pub name: String,
    pub mass: f64,
    /// Half extents of the collision box (x forward, y left, z up).
    pub half_extents: [f64; 3],
    /// Centre of the box (and of mass) in the link frame.
    pub box_center: [f64; 3],
}

/// One actuated revolute joint.
#[derive(Debug, Clone, PartialEq)]
pub struct JointModel {
    pub name: String,
    /// Index into [`RobotModel::links`].
    pub parent: usize,
    pub child: usize,
    /// The joint's position in the parent link's frame.
    pub origin: [f64; 3],
    /// Unit rotation axis (the same in both frames: origins do not rotate).
    pub axis: [f64; 3],
    pub lower: f64,
    pub upper: f64,
    /// Servo torque limit (N m).
    pub effort: f64,
}

/// The links and joints of a biped.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotModel {
    /// `links[0]` is the root (torso).
    pub links: Vec<LinkModel>,
    /// In [`JOINT_NAMES`] order.
    pub joints: Vec<JointModel>,
}

/// Why a URDF cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    #[error("URDF does not parse: {0}")]
    Parse(String),
    #[error("URDF has no joint named `{0}` (required: hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l)")]
    MissingJoint(String),
    #[error("joint `{joint}` refers to link `{link}`, which the URDF does not define")]
    MissingLink { joint: String, link: String },
    #[error("joint `{0}` has no limits: a <limit> with lower < upper and effort > 0 is required")]
    NoLimits(String),
    #[error("link `{0}` has a non-positive mass ({1} kg)")]
    NonPositiveMass(String, f64),
    #[error("link `{0}` needs one <box> collision shape")]
    NoBox(String),
    #[error("{0}")]
    Structure(String),
}

impl RobotModel {
    /// Where the two legs' joints differ in range or servo strength, as a sentence naming
    /// the first such pair; `None` for a symmetric robot. `[task] mirrored_legs` maps one
    /// network output to either leg's joint in turn, so it needs that symmetry.
    pub fn leg_asymmetry(&self) -> Option<String> {
        let (right, left) = self.joints.split_at(3);
        right.iter().zip(left).find_map(|(r, l)| {
            ((r.lower, r.upper, r.effort) != (l.lower, l.upper, l.effort)).then(|| {
                format!(
                    "joints `{}` and `{}` differ (range [{}, {}] effort {} against [{}, {}] effort {})",
                    r.name, l.name, r.lower, r.upper, r.effort, l.lower, l.upper, l.effort
                )
            })
        })
    }

    /// The built-in robot.
    pub fn builtin() -> RobotModel {
        RobotModel::from_urdf(BUILTIN_URDF).expect("the built-in URDF is valid")
    }

    /// Reads a robot from URDF text.
    pub fn from_urdf(text: &str) -> Result<RobotModel, RobotError> {
        let robot = urdf_rs::read_from_string(text).map_err(|e| RobotError::Parse(e.to_string()))?;
        let mut links: Vec<LinkModel> = Vec::new();
        let link_index = |name: &str, joint: &str, links: &mut Vec<LinkModel>| -> Result<usize, RobotError> {
            if let Some(i) = links.iter().position(|l| l.name == name) {
                return Ok(i);
            }
            let link = robot
                .links
                .iter()
                .find(|l| l.name == name)
                .ok_or_else(|| RobotError::MissingLink { joint: joint.to_string(), link: name.to_string() })?;
            let mass = link.inertial.mass.value;
            if mass.is_nan() || mass <= 0.0 {
                return Err(RobotError::NonPositiveMass(name.to_string(), mass));
            }
            let boxes: Vec<_> = link
                .collision
                .iter()
                .filter_map(|c| match &c.geometry {
                    urdf_rs::Geometry::Box { size } => Some((size.0, c.origin.xyz.0)),
                    _ => None,
                })
                .collect();
            let [(size, center)] = boxes[..] else { return Err(RobotError::NoBox(name.to_string())) };
            links.push(LinkModel {
                name: name.to_string(),
                mass,
                half_extents: size.map(|s| s / 2.0),
                box_center: center,
            });
            Ok(links.len() - 1)
        };
        let mut joints = Vec::with_capacity(6);
        for name in JOINT_NAMES {
            let j =
                robot.joints.iter().find(|j| j.name == name).ok_or_else(|| RobotError::MissingJoint(name.into()))?;
            if !matches!(j.joint_type, urdf_rs::JointType::Revolute) {
                return Err(RobotError::Structure(format!("joint `{name}` must be revolute")));
            }
            let l = &j.limit;
            if !(l.lower < l.upper && l.effort > 0.0) {
                return Err(RobotError::NoLimits(name.into()));
            }
            if j.origin.rpy.0.iter().any(|r| r.abs() > 1e-9) {
                return Err(RobotError::Structure(format!("joint `{name}`: origin rpy must be 0 (planar robot)")));
            }
            let axis = j.axis.xyz.0;
            let norm = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
            if norm < 1e-9 || axis[0].abs() > 1e-9 || axis[2].abs() > 1e-9 {
                return Err(RobotError::Structure(format!("joint `{name}`: axis must be along y (planar robot)")));
            }
            let parent = link_index(&j.parent.link, name, &mut links)?;
            let child = link_index(&j.child.link, name, &mut links)?;
            joints.push(JointModel {
                name: name.to_string(),
                parent,
                child,
                origin: j.origin.xyz.0,
                axis: axis.map(|a| a / norm),
                lower: l.lower,
                upper: l.upper,
                effort: l.effort,
            });
        }
        // The chain: hips on the root, then knee on the hip's child, ankle on the knee's.
        for side in [0, 3] {
            let (hip, knee, ankle) = (&joints[side], &joints[side + 1], &joints[side + 2]);
            if hip.parent != 0 || knee.parent != hip.child || ankle.parent != knee.child {
                return Err(RobotError::Structure(format!(
                    "joints `{}`, `{}`, `{}` must form a chain from the torso",
                    hip.name, knee.name, ankle.name
                )));
            }
        }
        if links.len() != 7 {
            return Err(RobotError::Structure(format!(
                "expected 7 distinct links on the chain, found {}",
                links.len()
            )));
        }
        Ok(RobotModel { links, joints })
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_has_seven_links_six_joints_and_the_reference_figures() {
        let r = RobotModel::builtin();
        assert_eq!(r.links.len(), 7);
        assert_eq!(r.joints.len(), 6);
        assert!((r.total_mass() - 79.5).abs() < 1e-9, "{}", r.total_mass());
        assert_eq!(r.links[0].name, "torso");
        assert_eq!(r.links[0].mass, 55.0);
        let j = |n: &str| r.joints.iter().find(|j| j.name == n).unwrap();
        assert_eq!((j("hip_r").lower, j("hip_r").upper, j("hip_r").effort), (-1.57, 1.57, 400.0));
        assert_eq!((j("knee_l").lower, j("knee_l").upper, j("knee_l").effort), (-1.57, 0.2, 200.0));
        assert_eq!((j("ankle_r").lower, j("ankle_r").upper, j("ankle_r").effort), (-0.7, 0.7, 100.0));
        assert_eq!(j("knee_r").origin, [0.0, 0.0, -0.41]);
    }

    fn edited(from: &str, to: &str) -> String {
        assert!(BUILTIN_URDF.contains(from));
        BUILTIN_URDF.replacen(from, to, 1)
    }

    #[test]
    fn malformed_urdfs_give_their_error() {
        assert!(matches!(RobotModel::from_urdf("<robot"), Err(RobotError::Parse(_))));
        let e = RobotModel::from_urdf(&edited("name=\"knee_l\"", "name=\"knee_x\"")).unwrap_err();
        assert_eq!(e, RobotError::MissingJoint("knee_l".into()));
        let e = RobotModel::from_urdf(&edited("<child link=\"foot_r\"/>", "<child link=\"shoe\"/>")).unwrap_err();
        assert!(matches!(e, RobotError::MissingLink { ref link, .. } if link == "shoe"), "{e}");
        let e = RobotModel::from_urdf(&edited(
            "lower=\"-0.7\" upper=\"0.7\" effort=\"100\"",
            "lower=\"0\" upper=\"0\" effort=\"0\"",
        ))
        .unwrap_err();
        assert_eq!(e, RobotError::NoLimits("ankle_r".into()));
        let e = RobotModel::from_urdf(&edited("<mass value=\"7.5\"/>", "<mass value=\"-1\"/>")).unwrap_err();
        assert!(matches!(e, RobotError::NonPositiveMass(ref l, _) if l == "upper_leg_r"), "{e}");
        assert!(e.to_string().contains("non-positive mass"));
    }

    #[test]
    fn a_leg_whose_joint_differs_from_the_other_legs_is_named() {
        assert_eq!(RobotModel::builtin().leg_asymmetry(), None);
        // The second knee limit in the file is the left knee's.
        let knee = "lower=\"-1.57\" upper=\"0.2\" effort=\"200\"";
        let at = BUILTIN_URDF.rfind(knee).unwrap();
        let text = format!(
            "{}lower=\"-1.2\" upper=\"0.2\" effort=\"200\"{}",
            &BUILTIN_URDF[..at],
            &BUILTIN_URDF[at + knee.len()..]
        );
        let robot = RobotModel::from_urdf(&text).unwrap();
        let problem = robot.leg_asymmetry().expect("the knees differ");
        assert!(problem.contains("`knee_r` and `knee_l`") && problem.contains("-1.2"), "{problem}");
    }
}
