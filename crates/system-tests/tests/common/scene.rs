//! The robot in 3D as a Foxglove client or a recording's reader sees it: each `foxglove.SceneUpdate`
//! of `/robot/scene` drawn from a plant state of the same time (its end effector that state's
//! position, its elbows the inverse kinematics of it), each `foxglove.FrameTransform` of `/robot/tf`
//! the same, and the frames at the scene's rate of simulated time.

use std::collections::BTreeMap;

use serde_json::Value;

/// What was seen of the states and the scene, by log time.
pub struct SceneCheck {
    geometry: five_bar::FiveBar,
    /// Each state: its log time, simulated time and position.
    states: Vec<(u64, f64, [f64; 2])>,
    /// Each scene frame: its log time and the linkage's points.
    frames: Vec<(u64, Vec<[f64; 2]>)>,
    /// Each end-effector transform: log time -> translation.
    end_effector: BTreeMap<u64, [f64; 2]>,
    bases: usize,
}

fn xy(v: &Value) -> [f64; 2] {
    [v["x"].as_f64().unwrap(), v["y"].as_f64().unwrap()]
}

fn close(a: [f64; 2], b: [f64; 2]) -> bool {
    (a[0] - b[0]).abs() <= 1e-9 && (a[1] - b[1]).abs() <= 1e-9
}

impl SceneCheck {
    /// For the robot of the run whose report is in `dir` (its config.toml).
    pub fn new(dir: &std::path::Path) -> SceneCheck {
        let toml = std::fs::read_to_string(dir.join("config.toml")).unwrap();
        let cfg = robot_config::Config::from_preset_and_toml(
            robot_config::Preset::Default,
            &toml,
            "config.toml",
        )
        .unwrap();
        SceneCheck {
            geometry: five_bar::FiveBar::from_config(&cfg.robot),
            states: vec![],
            frames: vec![],
            end_effector: BTreeMap::new(),
            bases: 0,
        }
    }

    /// One decoded message of `topic` at `log_time`.
    pub fn message(&mut self, topic: &str, log_time: u64, v: &Value) {
        match topic {
            "/plant/state" => {
                let x = v["x"].as_array().unwrap();
                let x = [x[0].as_f64().unwrap(), x[1].as_f64().unwrap()];
                self.states.push((log_time, v["t"].as_f64().unwrap(), x));
            }
            "/robot/scene" => {
                let entities = v["entities"].as_array().unwrap();
                let linkage = (entities.iter())
                    .find(|e| e["id"] == "linkage")
                    .unwrap_or_else(|| panic!("no linkage in {v}"));
                assert_eq!(linkage["frame_id"], "base", "{linkage}");
                let points = linkage["lines"][0]["points"].as_array().unwrap();
                self.frames
                    .push((log_time, points.iter().map(xy).collect()));
                for id in ["trajectories", "contact_force"] {
                    assert!(entities.iter().any(|e| e["id"] == id), "no {id} in {v}");
                }
            }
            "/robot/tf" => match v["child_frame_id"].as_str().unwrap() {
                "end_effector" => {
                    assert_eq!(v["parent_frame_id"], "base", "{v}");
                    self.end_effector.insert(log_time, xy(&v["translation"]));
                }
                "base" => {
                    assert_eq!(v["parent_frame_id"], "world", "{v}");
                    self.bases += 1;
                }
                other => panic!("a transform to {other}"),
            },
            _ => {}
        }
    }

    /// Every frame drawn from a state of its time, with the linkage closed by the inverse kinematics
    /// to 1e-9 m, each with its transforms; and `hz` frames a second of simulated time, as many as
    /// the states `seen_all` (every state was seen: exactly as many as the recorder drew) or at
    /// least as many as the states seen spanned. `lost`: the messages the way to this reader
    /// counted as dropped (a live client's), which may each cost a frame its transform or a
    /// transform its frame. How many frames it saw.
    pub fn assert_drawn(&self, hz: f64, seen_all: bool, lost: u64) -> usize {
        assert!(!self.frames.is_empty(), "no scene frame");
        let mut by_time: BTreeMap<u64, Vec<(f64, [f64; 2])>> = BTreeMap::new();
        for (at, t, x) in &self.states {
            by_time.entry(*at).or_default().push((*t, *x));
        }
        let mut times: Vec<f64> = Vec::new();
        let mut matched = 0;
        let mut without_transform = 0u64;
        for (at, points) in &self.frames {
            let a0 = points[2];
            // The monitor stamps the states it reads at once with one time, and a robot at rest has
            // one A0 in all of them: the frame's state is the first of those that was due (1 / hz
            // after the last frame's), as the scene picks it. A live client may not have it.
            let due = times
                .last()
                .map_or(f64::NEG_INFINITY, |t| t + 1.0 / hz - 1e-9);
            let states = by_time.get(at).map_or(&[][..], Vec::as_slice);
            match states.iter().find(|(t, x)| close(*x, a0) && *t >= due) {
                Some((t, _)) => {
                    times.push(*t);
                    matched += 1;
                }
                None => assert!(
                    !seen_all,
                    "frame at {at}: A0 {a0:?}, no state due after {due} s: {states:?}"
                ),
            }
            let pose = (self.geometry)
                .inverse(five_bar::V2::new(a0[0], a0[1]))
                .expect("A0 in the workspace");
            let [e3, e4] = [0, 1].map(|i| [pose.chain[i].elbow.x, pose.chain[i].elbow.y]);
            let base = [0, 1].map(|i| [self.geometry.base[i].x, self.geometry.base[i].y]);
            for (got, want) in points.iter().zip([base[0], e3, a0, e4, base[1]]) {
                assert!(close(*got, want), "frame at {at}: {points:?}");
            }
            match self.end_effector.get(at) {
                Some(ee) => assert!(close(*ee, a0), "transform {ee:?} against A0 {a0:?}"),
                None => without_transform += 1,
            }
        }
        let frames = self.frames.len() as u64;
        assert!(
            without_transform <= lost,
            "{without_transform} frames without their end-effector transform, {lost} messages lost"
        );
        assert!(
            self.bases.abs_diff(self.frames.len()) as u64 <= lost,
            "{} base transforms for {frames} frames, {lost} messages lost",
            self.bases
        );
        assert!(
            self.end_effector.len().abs_diff(self.frames.len()) as u64 <= lost,
            "{} end-effector transforms for {frames} frames, {lost} messages lost",
            self.end_effector.len()
        );
        // The rate: frames at least 1 / hz apart in simulated time, and as many as due.
        assert!(
            times.windows(2).all(|w| w[1] - w[0] >= 1.0 / hz - 1e-9),
            "{times:?}"
        );
        if seen_all {
            let mut next = f64::NEG_INFINITY;
            let mut due = 0;
            for (_, t, _) in &self.states {
                if *t >= next {
                    next = t + 1.0 / hz;
                    due += 1;
                }
            }
            assert_eq!(self.frames.len(), due, "frames against states");
        } else {
            let n = self.frames.len();
            assert!(
                matched * 10 >= n * 9,
                "{matched} of {n} frames with their state"
            );
            let span = times.last().unwrap() - times[0];
            assert!(
                times.len() as f64 >= 0.9 * span * hz,
                "{} frames over {span} s",
                times.len()
            );
        }
        self.frames.len()
    }
}

/// Every topic the shipped Foxglove layout names (its panels' topics and message paths) is one of
/// `recorded`.
pub fn assert_layout_topics_recorded(recorded: &BTreeMap<String, u64>) {
    fn strings<'a>(v: &'a Value, out: &mut Vec<&'a str>) {
        match v {
            Value::String(s) => out.push(s),
            Value::Array(a) => a.iter().for_each(|v| strings(v, out)),
            Value::Object(o) => o.iter().for_each(|(k, v)| {
                out.push(k);
                strings(v, out)
            }),
            _ => {}
        }
    }
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/foxglove-layout.json"
    );
    let layout: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut all = Vec::new();
    strings(&layout["configById"], &mut all);
    let topics: Vec<&str> = (all.iter())
        .filter(|s| s.starts_with('/'))
        .map(|s| s.split(['.', '{', '[']).next().unwrap())
        .collect();
    assert!(topics.len() >= 10, "{topics:?}");
    for t in topics {
        assert!(
            recorded.contains_key(t),
            "the layout's {t} is not recorded: {recorded:?}"
        );
    }
}
