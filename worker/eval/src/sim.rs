//! `BipedSim`: the robot in rapier3d, kept in the sagittal plane.
//!
//! Set-up (see `docs/SIMULATION.md` for the measurements behind it):
//! - a fixed anchor body without collider, and a multibody whose root joint locks the
//!   lateral translation and the roll and yaw rotations (x forward, z up, pitch about y
//!   free): the planar floating base that RAPIER-NOTES found to hold joints to 1e-7 m;
//! - the six revolute joints as multibody links with force-based PD position motors,
//!   torque-limited by the URDF efforts; self-contacts off, robot colliders interact with
//!   the ground group only;
//! - fixed step `1/physics_hz`, `solver_iterations` substeps, gravity 9.81.
//!
//! The world is built once ([`BipedSim::new`]) and cloned for every episode
//! ([`BipedSim::episode`]); rapier's `enhanced-determinism` makes an episode a pure
//! function of the controller and the seed.

use crate::conditions::{EpisodeConditions, Ground};
use crate::robot::RobotModel;
use neatwalk_shared::biped::BipedConfig;
use rapier3d::prelude::*;

/// Membership bit of the robot's colliders.
const ROBOT_GROUP: Group = Group::GROUP_1;
/// Membership bit of the ground.
const GROUND_GROUP: Group = Group::GROUP_2;

/// Pose of one link in the sagittal plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkPose {
    /// Forward position of the link frame (m).
    pub x: f32,
    /// Height of the link frame (m).
    pub z: f32,
    /// Rotation about -y (rad): positive turns the top of the link backward.
    pub pitch: f32,
}

/// The rapier sets of one world.
#[derive(Clone)]
struct World {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
}

/// A template world plus everything needed to run episodes in clones of it.
#[derive(Clone)]
pub struct BipedSim {
    robot: RobotModel,
    config: BipedConfig,
    template: World,
    params: IntegrationParameters,
    /// Body handle per link, in `robot.links` order.
    link_bodies: Vec<RigidBodyHandle>,
    /// Multibody joint handle per actuated joint, in `JOINT_NAMES` order.
    joint_handles: Vec<MultibodyJointHandle>,
    /// Collider of each foot (right, left).
    foot_colliders: [ColliderHandle; 2],
    /// The ground's collider (a flat box, or an episode's triangle mesh).
    ground_collider: ColliderHandle,
    /// The multibody joint from the fixed anchor to the torso (x, z and pitch free).
    root_joint: MultibodyJointHandle,
}

/// One running episode.
pub struct Episode<'a> {
    sim: &'a BipedSim,
    world: World,
    pipeline: PhysicsPipeline,
    ccd: CCDSolver,
    soft_bodies: SoftBodySet,
    gravity: Vector,
    /// Last commanded target per joint (rad).
    targets: [f64; 6],
    /// Servo stiffness per joint in this episode (N m / rad).
    kp: [f64; 6],
    /// Whether a push force is on the torso for the coming step.
    pushed: bool,
}

impl BipedSim {
    /// Builds the template world on flat ground.
    pub fn new(robot: RobotModel, config: BipedConfig) -> BipedSim {
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let impulse_joints = ImpulseJointSet::new();
        let mut multibody_joints = MultibodyJointSet::new();

        // Ground: a large fixed box whose top face is z = 0.
        let ground = bodies.insert(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.5)));
        let ground_collider = colliders.insert_with_parent(
            ColliderBuilder::cuboid(1000.0, 5.0, 0.5)
                .friction(config.friction as f32)
                .collision_groups(InteractionGroups::new(GROUND_GROUP, ROBOT_GROUP, InteractionTestMode::And)),
            ground,
            &mut bodies,
        );

        // Link frames in the start pose (all joints at 0): the torso at start_height.
        let mut frame = vec![[0.0f64; 3]; robot.links.len()];
        frame[0] = [0.0, 0.0, config.start_height];
        for j in &robot.joints {
            frame[j.child] = std::array::from_fn(|k| frame[j.parent][k] + j.origin[k]);
        }
        let anchor = bodies.insert(RigidBodyBuilder::fixed());
        let mut link_bodies = Vec::with_capacity(robot.links.len());
        let mut link_colliders = Vec::with_capacity(robot.links.len());
        for (i, link) in robot.links.iter().enumerate() {
            let f = frame[i];
            let body = bodies.insert(
                RigidBodyBuilder::dynamic()
                    .translation(Vector::new(f[0] as f32, f[1] as f32, f[2] as f32))
                    .can_sleep(false),
            );
            let [hx, hy, hz] = link.half_extents.map(|h| h as f32);
            let [cx, cy, cz] = link.box_center.map(|c| c as f32);
            let collider = colliders.insert_with_parent(
                ColliderBuilder::cuboid(hx, hy, hz)
                    .translation(Vector::new(cx, cy, cz))
                    .mass(link.mass as f32)
                    .friction(config.friction as f32)
                    .collision_groups(InteractionGroups::new(ROBOT_GROUP, GROUND_GROUP, InteractionTestMode::And)),
                body,
                &mut bodies,
            );
            link_bodies.push(body);
            link_colliders.push(collider);
        }
        // Planar floating base: free x, z and pitch; locked y, roll, yaw.
        let root = GenericJointBuilder::new(JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z)
            .local_anchor1(Vector::new(0.0, 0.0, config.start_height as f32))
            .local_anchor2(Vector::ZERO)
            .contacts_enabled(false)
            .build();
        let root_handle = multibody_joints.insert(anchor, link_bodies[0], root, true).expect("root joint");
        let mut joint_handles = Vec::with_capacity(6);
        for j in &robot.joints {
            let [ax, ay, az] = j.axis.map(|a| a as f32);
            let [ox, oy, oz] = j.origin.map(|o| o as f32);
            let joint = RevoluteJointBuilder::new(Vector::new(ax, ay, az))
                .local_anchor1(Vector::new(ox, oy, oz))
                .local_anchor2(Vector::ZERO)
                .limits([j.lower as f32, j.upper as f32])
                .motor_model(MotorModel::ForceBased)
                .motor_position(0.0, config.kp as f32, config.kd as f32)
                .motor_max_force(j.effort as f32)
                .contacts_enabled(false);
            let h = multibody_joints.insert(link_bodies[j.parent], link_bodies[j.child], joint, true).expect("joint");
            joint_handles.push(h);
        }
        if let Some((mb, _)) = multibody_joints.get_mut(root_handle) {
            mb.set_self_contacts_enabled(false);
        }
        let foot = |side: usize| link_colliders[robot.joints[side + 2].child];
        let foot_colliders = [foot(0), foot(3)];

        let params = IntegrationParameters {
            dt: (1.0 / config.physics_hz) as f32,
            num_solver_iterations: config.solver_iterations,
            num_internal_pgs_iterations: config.solver_pgs_iterations,
            ..IntegrationParameters::default()
        };
        let template = World {
            bodies,
            colliders,
            impulse_joints,
            multibody_joints,
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
        };
        BipedSim {
            robot,
            config,
            template,
            params,
            link_bodies,
            joint_handles,
            foot_colliders,
            ground_collider,
            root_joint: root_handle,
        }
    }

    /// The robot model.
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// The episode settings.
    pub fn config(&self) -> &BipedConfig {
        &self.config
    }

    /// A fresh episode: a clone of the template world under `conditions` (ground,
    /// friction, masses, servo strengths, start pose). The nominal conditions touch
    /// nothing, so a nominal episode is exactly the template.
    pub fn episode(&self, conditions: &EpisodeConditions) -> Episode<'_> {
        let mut world = self.template.clone();
        if let Ground::Profile { .. } = &conditions.ground {
            // The flat box becomes one continuous triangle mesh on the same ground body
            // (handles unchanged): two triangles a cell, lateral width as the box, with
            // parry's internal-edge fix so nothing catches on the joins. A mesh rather
            // than parry's height field: on the same profile a held pose pushed at 30 N s
            // fell 19 times in 100 on the height field, 8 on the mesh, 4 on the plane
            // (docs/RESULTS.md, "The end of the ground"); and a mesh keeps each vertex
            // where the profile puts it, whatever the ground's length.
            let vertices: Vec<Vector> = conditions
                .ground
                .vertices()
                .iter()
                .flat_map(|&(x, z)| [-5.0, 5.0].map(|y| Vector::new(x as f32, y, z as f32)))
                .collect();
            let cells = (vertices.len() / 2 - 1) as u32;
            // Cell i spans vertices 2i, 2i+1 (at x_i) and 2i+2, 2i+3 (at x_i+1); both
            // triangles wound to face up.
            let triangles =
                (0..cells).flat_map(|i| [[2 * i, 2 * i + 2, 2 * i + 3], [2 * i, 2 * i + 3, 2 * i + 1]]).collect();
            let shape = SharedShape::trimesh_with_flags(vertices, triangles, TriMeshFlags::FIX_INTERNAL_EDGES)
                .expect("a profile of two or more vertices is a valid mesh");
            let ground = &mut world.colliders[self.ground_collider];
            ground.set_shape(shape);
            // The ground body sits at z = -0.5 (the box's centre): the mesh in world
            // coordinates.
            ground.set_translation_wrt_parent(Vector::new(0.0, 0.0, 0.5));
        }
        if conditions.friction_scale != 1.0 {
            let mu = (self.config.friction * conditions.friction_scale) as f32;
            for (_, c) in world.colliders.iter_mut() {
                c.set_friction(mu);
            }
        }
        for ((link, &scale), &body) in self.robot.links.iter().zip(&conditions.mass_scale).zip(&self.link_bodies) {
            if scale != 1.0 {
                let collider = world.bodies[body].colliders()[0];
                world.colliders[collider].set_mass((link.mass * scale) as f32);
            }
        }
        let kp: [f64; 6] = std::array::from_fn(|i| self.config.kp * conditions.kp_scale[i]);
        let mut episode = Episode {
            sim: self,
            world,
            pipeline: PhysicsPipeline::new(),
            ccd: CCDSolver::new(),
            soft_bodies: SoftBodySet::new(),
            gravity: Vector::new(0.0, 0.0, -9.81),
            targets: [0.0; 6],
            kp,
            pushed: false,
        };
        if conditions.kp_scale != [1.0; 6] {
            for i in 0..6 {
                episode.set_motor(i, 0.0);
            }
        }
        if let Some(offsets) = conditions.start_pose {
            episode.perturb_start_pose(&offsets);
        }
        episode
    }
}

/// World corners `(x, z)` of a link's box in the side view.
pub fn corners(pose: &LinkPose, half: [f64; 3], center: [f64; 3]) -> [(f32, f32); 4] {
    let (s, c) = pose.pitch.sin_cos();
    let (hx, hz) = (half[0] as f32, half[2] as f32);
    let (cx, cz) = (center[0] as f32, center[2] as f32);
    [(-hx, -hz), (hx, -hz), (hx, hz), (-hx, hz)].map(|(px, pz)| {
        let (lx, lz) = (cx + px, cz + pz);
        (pose.x + c * lx - s * lz, pose.z + s * lx + c * lz)
    })
}

/// Rotation of a body about -y, from its quaternion (the body only rotates about y).
fn pitch_of(rotation: &Rotation) -> f32 {
    -2.0 * rotation.y.atan2(rotation.w)
}

/// Wraps an angle to (-pi, pi].
fn wrap(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    let mut a = a % two_pi;
    if a > std::f32::consts::PI {
        a -= two_pi;
    } else if a <= -std::f32::consts::PI {
        a += two_pi;
    }
    a
}

impl Episode<'_> {
    /// Advances one physics step.
    pub fn step(&mut self) {
        let w = &mut self.world;
        self.pipeline.step(
            self.gravity,
            &self.sim.params,
            &mut w.islands,
            &mut w.broad_phase,
            &mut w.narrow_phase,
            &mut w.bodies,
            &mut w.colliders,
            &mut w.impulse_joints,
            &mut w.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
        if self.pushed {
            w.bodies[self.sim.link_bodies[0]].reset_forces(true);
            self.pushed = false;
        }
    }

    /// Sets the servo target of every joint (rad; clamped to the joint's range).
    pub fn set_targets(&mut self, targets: &[f64; 6]) {
        for (i, j) in self.sim.robot.joints.iter().enumerate() {
            let t = targets[i].clamp(j.lower, j.upper);
            if t != self.targets[i] {
                self.set_motor(i, t);
            }
        }
    }

    /// Points joint `i`'s servo at `target` with this episode's stiffness.
    fn set_motor(&mut self, i: usize, target: f64) {
        self.targets[i] = target;
        let (kp, kd) = (self.kp[i] as f32, self.sim.config.kd as f32);
        if let Some((mb, link)) = self.world.multibody_joints.get_mut(self.sim.joint_handles[i])
            && let Some(l) = mb.link_mut(link)
        {
            l.joint.data.set_motor_position(JointAxis::AngX, target as f32, kp, kd);
        }
    }

    /// The servo stiffness of each joint in this episode (N m / rad).
    pub fn kp(&self) -> &[f64; 6] {
        &self.kp
    }

    /// Offsets the six joint angles and the torso pitch (`offsets[6]`, about -y) of the
    /// start pose, then moves the robot vertically so that its lowest point is where it
    /// was: a perturbed pose that starts neither buried in the ground nor dropped.
    fn perturb_start_pose(&mut self, offsets: &[f64; 7]) {
        let lowest = |e: &Episode<'_>| {
            (0..e.sim.robot.links.len())
                .flat_map(|i| {
                    let link = &e.sim.robot.links[i];
                    corners(&e.link_pose(i), link.half_extents, link.box_center)
                })
                .map(|(_, z)| z)
                .fold(f32::INFINITY, f32::min)
        };
        let before = lowest(self);
        let sim = self.sim;
        let w = &mut self.world;
        for (i, &h) in sim.joint_handles.iter().enumerate() {
            // The revolute axes turn about -y, like the pitch.
            let sign = sim.robot.joints[i].axis[1].signum() as f32;
            if let Some((mb, link)) = w.multibody_joints.get_mut(h)
                && let Some(l) = mb.link_mut(link)
            {
                l.joint.apply_displacement(&[-sign * offsets[i] as f32]);
            }
        }
        let lift = |w: &mut World, dz: f32, dpitch: f32| {
            if let Some((mb, link)) = w.multibody_joints.get_mut(sim.root_joint) {
                if let Some(l) = mb.link_mut(link) {
                    // Free coordinates of the root joint: x, z, then the rotation about +y.
                    l.joint.apply_displacement(&[0.0, dz, dpitch]);
                }
                mb.forward_kinematics(&w.bodies, false);
                mb.update_rigid_bodies(&mut w.bodies, true);
            }
        };
        lift(w, 0.0, -offsets[6] as f32);
        let after = lowest(self);
        lift(&mut self.world, before - after, 0.0);
    }

    /// The last commanded targets (rad).
    pub fn targets(&self) -> &[f64; 6] {
        &self.targets
    }

    /// Pose of a link.
    pub fn link_pose(&self, link: usize) -> LinkPose {
        let b = &self.world.bodies[self.sim.link_bodies[link]];
        let t = b.translation();
        LinkPose { x: t.x, z: t.z, pitch: pitch_of(b.rotation()) }
    }

    /// Poses of every link, in `robot.links` order.
    pub fn poses(&self) -> Vec<LinkPose> {
        (0..self.sim.link_bodies.len()).map(|i| self.link_pose(i)).collect()
    }

    /// Torso linear velocity `(forward, vertical)` in m/s.
    pub fn torso_velocity(&self) -> (f32, f32) {
        let v = self.world.bodies[self.sim.link_bodies[0]].linvel();
        (v.x, v.z)
    }

    /// Torso pitch rate (rad/s), the sign of [`LinkPose::pitch`] (about -y).
    pub fn torso_pitch_rate(&self) -> f32 {
        -self.world.bodies[self.sim.link_bodies[0]].angvel().y
    }

    /// The whole robot's centre of mass: forward position (m) and forward velocity (m/s),
    /// from each link's mass as this episode has it.
    pub fn centre_of_mass(&self) -> (f32, f32) {
        let (mut mass, mut moment, mut momentum) = (0.0f32, 0.0f32, 0.0f32);
        for &h in &self.sim.link_bodies {
            let b = &self.world.bodies[h];
            mass += b.mass();
            moment += b.mass() * b.center_of_mass().x;
            momentum += b.mass() * b.linvel().x;
        }
        (moment / mass, momentum / mass)
    }

    /// Poses of the two foot links (right, left): their frames are at the ankles.
    pub fn feet(&self) -> [LinkPose; 2] {
        [2, 5].map(|ankle| self.link_pose(self.sim.robot.joints[ankle].child))
    }

    /// Joint angles (rad), in `JOINT_NAMES` order.
    pub fn joint_angles(&self) -> [f32; 6] {
        std::array::from_fn(|i| {
            let j = &self.sim.robot.joints[i];
            wrap(self.link_pose(j.child).pitch - self.link_pose(j.parent).pitch)
        })
    }

    /// Joint angular velocities (rad/s), in `JOINT_NAMES` order.
    pub fn joint_velocities(&self) -> [f32; 6] {
        std::array::from_fn(|i| {
            let j = &self.sim.robot.joints[i];
            let w = |l: usize| -self.world.bodies[self.sim.link_bodies[l]].angvel().y;
            w(j.child) - w(j.parent)
        })
    }

    /// Whether each foot (right, left) touches the ground.
    pub fn foot_contacts(&self) -> [bool; 2] {
        self.sim
            .foot_colliders
            .map(|c| self.world.narrow_phase.contact_pairs_with(c).any(|p| p.has_any_active_contact()))
    }

    /// A horizontal impulse on the torso (N s), delivered during the next step as a force
    /// of `impulse / dt`. An impulse applied to a multibody link's body is overwritten by
    /// the multibody's own velocities (it did nothing at all until this was found); the
    /// multibody does read its links' forces.
    pub fn push_torso(&mut self, impulse: f64) {
        let force = (impulse / f64::from(self.sim.params.dt)) as f32;
        self.world.bodies[self.sim.link_bodies[0]].add_force(Vector::new(force, 0.0, 0.0), true);
        self.pushed = true;
    }

    /// Largest linear speed of any link (m/s), for stability checks.
    pub fn max_speed(&self) -> f32 {
        self.sim.link_bodies.iter().map(|&h| self.world.bodies[h].linvel().length()).fold(0.0, f32::max)
    }

    /// Largest distance between a joint's anchor as seen from the parent and from the
    /// child (m): zero for a perfect joint.
    pub fn max_joint_error(&self) -> f32 {
        let mut worst = 0.0f32;
        for j in &self.sim.robot.joints {
            let p = &self.world.bodies[self.sim.link_bodies[j.parent]];
            let c = &self.world.bodies[self.sim.link_bodies[j.child]];
            let [ox, oy, oz] = j.origin.map(|o| o as f32);
            let from_parent = *p.position() * Vector::new(ox, oy, oz);
            let from_child = c.translation();
            worst = worst.max((from_parent - from_child).length());
        }
        worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rapier3d::parry::query::Ray;

    #[test]
    fn the_physical_ground_is_the_profile_that_replays_draw() {
        // Rays cast down onto the ground's collider must meet `Ground::height_at`, the
        // profile that replays draw, at every x, between vertices too (the collider sits
        // on the box's body, half a metre below its origin).
        let sim = BipedSim::new(RobotModel::builtin(), BipedConfig::default());
        let heights = (0..41).map(|i| if i < 4 { 0.0 } else { 0.02 * ((i * 7 % 5) as f64 - 2.0) }).collect();
        let ground = Ground::Profile { start_x: -1.0, spacing: 0.25, heights };
        let conditions =
            EpisodeConditions { ground: ground.clone(), ..EpisodeConditions::nominal(sim.robot().links.len()) };
        let mut episode = sim.episode(&conditions);
        // rapier moves a collider to its new place when it steps.
        episode.step();
        let collider = &episode.world.colliders[sim.ground_collider];
        for k in 0..200 {
            let x = -0.9 + k as f64 * 0.047;
            let ray = Ray::new(Vector::new(x as f32, 0.0, 1.0), Vector::new(0.0, 0.0, -1.0));
            let toi =
                collider.shape().cast_ray(collider.position(), &ray, 10.0, true).expect("the ray meets the ground");
            let (physics, drawn) = (1.0 - f64::from(toi), ground.height_at(x));
            assert!((physics - drawn).abs() < 1e-5, "x = {x}: the physics has {physics}, the profile {drawn}");
        }
    }
}
