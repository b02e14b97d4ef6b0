//! The robot in 3D for Foxglove's 3D panel, from the recorded states and commands: the five-bar
//! linkage (Table 1's base width and link lengths; the elbows A3 and A4 from the measured position of
//! A0 by the inverse kinematics), the desired trajectory x_d and the admittance trajectory x_r (24) as
//! line strips of their last [`TRAIL_S`] seconds, the wall when the scenario has one, and the
//! force-sensor reading f_h at A0 as an arrow; as Foxglove's well-known `foxglove.SceneUpdate` and
//! `foxglove.FrameTransform` (protobuf, from the `foxglove` crate), at a decimated rate.
//!
//! Pure: states and commands in, messages out; the caller gives the wall-clock time. It runs on the
//! recorder's thread, never on a 1 kHz path.

use std::collections::VecDeque;

use five_bar::V2;
use five_bar::kinematics::FiveBar;
use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, Duration, FrameTransform, LinePrimitive, Point3, Pose,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use ipc_types::{ControlCommand, PlantState};

/// The default rate of the scene, Hz (`supervisor run --scene-hz`), for a loop of 1 kHz or slower.
pub const DEFAULT_SCENE_HZ: u32 = 30;

/// The scene's rate when `--scene-hz` is not given, for a loop period of `period_us`: none faster
/// than 1 kHz, where in one measurement (docs/RESULTS.md) the 10 kHz stack missed more commands
/// with the scene on; the cause is not found yet.
pub fn default_hz(period_us: u32) -> u32 {
    if period_us >= 1000 {
        DEFAULT_SCENE_HZ
    } else {
        0
    }
}
/// How much of x_d and x_r the line strips show, s.
pub const TRAIL_S: f64 = 2.0;
/// The fixed frame, and the robot's base frame: its x-y plane is the robot's (y up, against gravity),
/// turned upright in the fixed frame, whose z is up in Foxglove.
pub const WORLD_FRAME: &str = "world";
pub const BASE_FRAME: &str = "base";
/// The frame of the end effector A0 (a translation from the base).
pub const END_EFFECTOR_FRAME: &str = "end_effector";
/// The arrow's length per newton of f_h, m/N.
const FORCE_SCALE_M_PER_N: f64 = 0.05;
const LINK_THICKNESS_M: f64 = 0.012;
const JOINT_DIAMETER_M: f64 = 0.025;

/// One frame of the scene: the entities, and the transforms world -> base and base -> end effector.
pub struct Frame {
    pub update: SceneUpdate,
    pub transforms: [FrameTransform; 2],
}

/// The joints of the linkage at one position of A0, in the base frame (m): A1, A3, A0, A4, A2 along
/// the chain; the elbows are `None` where the inverse kinematics has no answer (outside the
/// workspace, or near a singular chain).
pub fn joints(geometry: &FiveBar, x: [f64; 2]) -> ([f64; 2], Option<[[f64; 2]; 2]>, [f64; 2]) {
    let elbows = geometry.inverse(V2::new(x[0], x[1])).map(|p| {
        let e = |i: usize| [p.chain[i].elbow.x, p.chain[i].elbow.y];
        [e(0), e(1)]
    });
    let b = |i: usize| [geometry.base[i].x, geometry.base[i].y];
    (b(0), elbows, b(1))
}

/// The scene's state: the geometry, the wall, the decimation and the trails.
pub struct Scene {
    geometry: FiveBar,
    /// The wall's switch-on time (simulated s) and height y (m).
    wall: Option<(f64, f64)>,
    every_s: f64,
    next_t: f64,
    trail_len: usize,
    desired: VecDeque<[f64; 2]>,
    admittance: VecDeque<[f64; 2]>,
    /// The newest command's x_d and x_r.
    latest: Option<([f64; 2], [f64; 2])>,
}

impl Scene {
    /// The scene of `cfg`'s robot at `hz` (None: 0, no scene).
    pub fn new(cfg: &robot_config::Config, hz: u32) -> Option<Scene> {
        (hz > 0).then(|| Scene {
            geometry: FiveBar::from_config(&cfg.robot),
            wall: cfg.scenario.wall.as_ref().map(|w| (w.at_s, w.y)),
            every_s: 1.0 / f64::from(hz),
            next_t: f64::NEG_INFINITY,
            trail_len: (TRAIL_S * f64::from(hz)).ceil() as usize + 1,
            desired: VecDeque::new(),
            admittance: VecDeque::new(),
            latest: None,
        })
    }

    /// Takes the newest command's trajectories.
    pub fn command(&mut self, c: &ControlCommand) {
        if c.desired_trajectory
            .iter()
            .chain(&c.admittance_trajectory)
            .all(|v| v.is_finite())
        {
            self.latest = Some((c.desired_trajectory, c.admittance_trajectory));
        }
    }

    /// The frame of state `s` when one is due (every `1 / hz` s of simulated time), stamped with the
    /// wall-clock time `wall_ns`; a state with a non-finite position draws nothing.
    pub fn state(&mut self, s: &PlantState, wall_ns: u64) -> Option<Frame> {
        if !(s.t >= self.next_t && s.x.iter().chain(&s.f_sensor).all(|v| v.is_finite())) {
            return None;
        }
        // From this state's time, not the last due time: after a stall, one frame, not a burst.
        self.next_t = s.t + self.every_s;
        if let Some((d, r)) = self.latest {
            push(&mut self.desired, d, self.trail_len);
            push(&mut self.admittance, r, self.trail_len);
        }
        let at = timestamp(wall_ns);
        let mut entities = vec![self.linkage(s.x, at), self.trails(at), force(s, at)];
        if let Some((_, y)) = self.wall.filter(|(from, _)| s.t >= *from) {
            entities.push(self.wall_entity(y, at));
        }
        Some(Frame {
            update: SceneUpdate {
                deletions: vec![],
                entities,
            },
            transforms: [
                transform(at, WORLD_FRAME, BASE_FRAME, [0.0; 2], upright()),
                transform(at, BASE_FRAME, END_EFFECTOR_FRAME, s.x, identity()),
            ],
        })
    }

    /// The links A1-A3-A0-A4-A2 and the base A1-A2 as lines, the joints as spheres (the motors grey,
    /// the elbows white, A0 red).
    fn linkage(&self, x: [f64; 2], at: Timestamp) -> SceneEntity {
        let (a1, elbows, a2) = joints(&self.geometry, x);
        let chain: Vec<[f64; 2]> = match elbows {
            Some([a3, a4]) => vec![a1, a3, x, a4, a2],
            None => vec![a1, a2],
        };
        let sphere = |p: [f64; 2], scale: f64, color: Color| SpherePrimitive {
            pose: Some(pose(p, identity())),
            size: Some(cube(JOINT_DIAMETER_M * scale)),
            color: Some(color),
        };
        let mut spheres = vec![
            sphere(a1, 1.6, rgba(0.4, 0.4, 0.45, 1.0)),
            sphere(a2, 1.6, rgba(0.4, 0.4, 0.45, 1.0)),
            sphere(x, 1.2, rgba(0.9, 0.15, 0.1, 1.0)),
        ];
        if let Some([a3, a4]) = elbows {
            spheres.push(sphere(a3, 1.0, rgba(0.95, 0.95, 0.95, 1.0)));
            spheres.push(sphere(a4, 1.0, rgba(0.95, 0.95, 0.95, 1.0)));
        }
        SceneEntity {
            lines: vec![
                line(&chain, LINK_THICKNESS_M, rgba(0.25, 0.5, 0.85, 1.0)),
                line(&[a1, a2], LINK_THICKNESS_M, rgba(0.3, 0.3, 0.3, 1.0)),
            ],
            spheres,
            ..entity("linkage", at)
        }
    }

    /// x_d (blue) and x_r (green) over the last [`TRAIL_S`] seconds.
    fn trails(&self, at: Timestamp) -> SceneEntity {
        let pts = |q: &VecDeque<[f64; 2]>| q.iter().copied().collect::<Vec<_>>();
        SceneEntity {
            lines: vec![
                line(&pts(&self.desired), 0.004, rgba(0.2, 0.4, 1.0, 1.0)),
                line(&pts(&self.admittance), 0.004, rgba(0.1, 0.8, 0.3, 1.0)),
            ],
            ..entity("trajectories", at)
        }
    }

    /// The wall at height `y`: a thin slab across the workspace, seen edge-on in the robot's plane.
    fn wall_entity(&self, y: f64, at: Timestamp) -> SceneEntity {
        let width = self.geometry.base[1].x.abs() + 2.0 * self.geometry.passive_len[0];
        let centre = [self.geometry.base[1].x / 2.0, y + 0.005];
        SceneEntity {
            cubes: vec![CubePrimitive {
                pose: Some(pose(centre, identity())),
                size: Some(Vector3 {
                    x: width,
                    y: 0.01,
                    z: 0.2,
                }),
                color: Some(rgba(0.6, 0.6, 0.6, 0.5)),
            }],
            ..entity("wall", at)
        }
    }
}

/// The force-sensor reading f_h at A0, an arrow along it of [`FORCE_SCALE_M_PER_N`] per newton.
fn force(s: &PlantState, at: Timestamp) -> SceneEntity {
    let [fx, fy] = s.f_sensor;
    let n = fx.hypot(fy);
    let len = n * FORCE_SCALE_M_PER_N;
    let half = 0.5 * fy.atan2(fx);
    SceneEntity {
        arrows: vec![ArrowPrimitive {
            pose: Some(pose(s.x, quaternion([0.0, 0.0, half.sin()], half.cos()))),
            shaft_length: 0.75 * len,
            shaft_diameter: 0.006,
            head_length: 0.25 * len,
            head_diameter: 0.015,
            color: Some(rgba(1.0, 0.6, 0.0, 1.0)),
        }],
        ..entity("contact_force", at)
    }
}

fn push(q: &mut VecDeque<[f64; 2]>, p: [f64; 2], cap: usize) {
    if q.len() == cap {
        q.pop_front();
    }
    q.push_back(p);
}

/// An entity of the base frame that stays until the next frame replaces it (same id).
fn entity(id: &str, at: Timestamp) -> SceneEntity {
    SceneEntity {
        timestamp: Some(at),
        frame_id: BASE_FRAME.into(),
        id: id.into(),
        lifetime: Some(Duration::new(0, 0)),
        frame_locked: false,
        ..Default::default()
    }
}

fn line(points: &[[f64; 2]], thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
        pose: Some(pose([0.0; 2], identity())),
        thickness,
        scale_invariant: false,
        points: points.iter().map(|p| point(*p)).collect(),
        color: Some(color),
        colors: vec![],
        indices: vec![],
    }
}

fn point([x, y]: [f64; 2]) -> Point3 {
    Point3 { x, y, z: 0.0 }
}

fn pose([x, y]: [f64; 2], orientation: Quaternion) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z: 0.0 }),
        orientation: Some(orientation),
    }
}

fn cube(d: f64) -> Vector3 {
    Vector3 { x: d, y: d, z: d }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn quaternion([x, y, z]: [f64; 3], w: f64) -> Quaternion {
    Quaternion { x, y, z, w }
}

fn identity() -> Quaternion {
    quaternion([0.0; 3], 1.0)
}

/// +90 degrees about x: the base's y (up in the robot's plane) along the fixed frame's z.
fn upright() -> Quaternion {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    quaternion([h, 0.0, 0.0], h)
}

fn transform(
    at: Timestamp,
    parent: &str,
    child: &str,
    [x, y]: [f64; 2],
    rotation: Quaternion,
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(at),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(Vector3 { x, y, z: 0.0 }),
        rotation: Some(rotation),
    }
}

fn timestamp(wall_ns: u64) -> Timestamp {
    let sec = u32::try_from(wall_ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (wall_ns % 1_000_000_000) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t: f64, x: [f64; 2]) -> PlantState {
        let mut s = PlantState::new();
        s.t = t;
        s.x = x;
        s.f_sensor = [0.0, -2.0];
        s
    }

    #[test]
    fn frames_come_at_the_set_rate_of_simulated_time() {
        let cfg = robot_config::Config::default();
        let mut scene = Scene::new(&cfg, 50).unwrap();
        let x = cfg.reference.centre;
        let frames = (0..1000)
            .filter(|k| scene.state(&state(*k as f64 * 1e-3, x), 0).is_some())
            .count();
        assert_eq!(frames, 50);
        assert!(Scene::new(&cfg, 0).is_none());
        // By default at 1 kHz and slower, none at 10 kHz.
        assert_eq!(
            (default_hz(1000), default_hz(10_000), default_hz(100)),
            (30, 30, 0)
        );
    }

    #[test]
    fn the_linkage_closes_at_the_measured_end_effector() {
        let cfg = robot_config::Config::default();
        let geometry = FiveBar::from_config(&cfg.robot);
        let mut scene = Scene::new(&cfg, 30).unwrap();
        let x = [cfg.reference.centre[0] + 0.01, cfg.reference.centre[1]];
        let f = scene
            .state(&state(0.0, x), 1_700_000_000_000_000_000)
            .unwrap();
        let linkage = &f.update.entities[0];
        let pts = &linkage.lines[0].points;
        assert_eq!(pts.len(), 5);
        let (a1, elbows, a2) = joints(&geometry, x);
        let [a3, a4] = elbows.unwrap();
        for (p, want) in pts.iter().zip([a1, a3, x, a4, a2]) {
            assert_eq!([p.x, p.y], want);
        }
        // Each link has its Table 1 length.
        let len = |a: &Point3, b: &Point3| (a.x - b.x).hypot(a.y - b.y);
        let l = cfg.robot.link_length;
        for (i, want) in [l[0], l[2], l[3], l[1]].into_iter().enumerate() {
            assert!((len(&pts[i], &pts[i + 1]) - want).abs() < 1e-9, "link {i}");
        }
        let t = f.transforms[1].translation.unwrap();
        assert_eq!([t.x, t.y], x);
        // The force points down: an arrow rotated -90 degrees about z.
        let q = f.update.entities[2].arrows[0]
            .pose
            .unwrap()
            .orientation
            .unwrap();
        assert!((q.z + std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
    }

    #[test]
    fn a_state_off_the_wire_with_nan_draws_nothing() {
        let cfg = robot_config::Config::default();
        let mut scene = Scene::new(&cfg, 30).unwrap();
        assert!(scene.state(&state(0.0, [f64::NAN, 0.5]), 0).is_none());
    }
}
