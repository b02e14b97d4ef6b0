//! Parameter sections. Every default is documented; see the crate docs for where it comes from.

use serde::{Deserialize, Serialize};

use crate::Preset;
pub use ipc_types::{Loop, PerLoop, PerProcess, Process};

/// The whole configuration of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The preset the other values started from (informational; the values below are what runs).
    pub preset: Preset,
    pub timing: Timing,
    pub robot: Robot,
    pub environment: Environment,
    pub reference: Reference,
    pub controller: ControllerParams,
    pub estimator: EstimatorParams,
    pub safety: Safety,
    pub realtime: Realtime,
    pub scenario: Scenario,
    pub faults: Faults,
    pub fleet: Fleet,
}

/// Periods of the loops.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Timing {
    /// Plant and controller period T = L, in microseconds. Default 1000 (1 kHz).
    pub period_us: u32,
    /// RK4 sub-steps per plant period. Default 5 (a 200 us step at 1 kHz: 2, 5, 10 and 100 steps
    /// give the same figures to 0.1 %, docs/RESULTS.md).
    pub rk4_substeps: u32,
    /// Estimator period in microseconds. Default 10000 (100 Hz).
    pub estimator_period_us: u32,
    /// What the simulated robot does when the machine did not run the plant for a while (a wake-up
    /// more than one period late): `pause` (it does not move meanwhile; simulated time falls behind)
    /// or `catch-up` (as on hardware: the missed periods are integrated with the held command, each a
    /// missed command). Default `pause`.
    pub overrun: OverrunPolicy,
    /// When the supervisor's monitor wakes, as a fraction of the plant period after the plant's tick
    /// (every loop's deadlines are on one grid from the arming instant). Default 0.5: half a period
    /// away from the plant, so no two timers of the run fire at once.
    pub monitor_phase: f64,
    /// When the estimator wakes, as a fraction of the plant period after the plant's tick. Default 0.5.
    pub estimator_phase: f64,
}

/// What the plant does with the periods a late wake-up missed.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum OverrunPolicy {
    /// The robot does not move while the machine does not run it: one late wake-up executes one tick,
    /// and simulated time falls behind wall-clock time by the stall (the report gives the real-time
    /// factor). A stall of the whole machine then trips nothing; every deadline counts executed ticks.
    #[default]
    Pause,
    /// As on hardware, where the robot moves on while the computer stalls: the missed periods are
    /// integrated with the held command and counted as executed ticks (and as missed commands).
    CatchUp,
}

impl OverrunPolicy {
    /// The ticks a wake-up that missed `missed_periods` periods executes.
    pub fn ticks(self, missed_periods: u64) -> u64 {
        match self {
            OverrunPolicy::Pause => 1,
            OverrunPolicy::CatchUp => 1 + missed_periods,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            OverrunPolicy::Pause => "pause",
            OverrunPolicy::CatchUp => "catch-up",
        }
    }
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            period_us: 1000,
            rk4_substeps: 5,
            estimator_period_us: 10_000,
            overrun: OverrunPolicy::Pause,
            monitor_phase: 0.5,
            estimator_phase: 0.5,
        }
    }
}

impl Timing {
    /// Where a loop wakes after the plant's tick on the run's grid, ns: the plant at 0, the monitor and
    /// the estimator at their configured phase; the controller has no clock of its own (0).
    pub fn phase_ns(&self, l: Loop) -> u64 {
        let fraction = match l {
            Loop::Plant | Loop::Controller | Loop::Bridge => 0.0,
            Loop::Monitor => self.monitor_phase,
            Loop::Estimator => self.estimator_phase,
        };
        (fraction * self.period_ns() as f64) as u64
    }
    /// The monitor's offset after the plant's tick, ns.
    pub fn monitor_phase_ns(&self) -> u64 {
        self.phase_ns(Loop::Monitor)
    }
    /// The estimator's offset after the plant's tick, ns.
    pub fn estimator_phase_ns(&self) -> u64 {
        self.phase_ns(Loop::Estimator)
    }
    /// The period in seconds.
    pub fn period_s(&self) -> f64 {
        self.period_us as f64 * 1e-6
    }
    /// The plant period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_us as u64 * 1000
    }
    /// The estimator period, ns.
    pub fn estimator_period_ns(&self) -> u64 {
        self.estimator_period_us as u64 * 1000
    }
    /// How many plant periods make one estimator period (at least 1).
    pub fn estimator_decimation(&self) -> u32 {
        (self.estimator_period_us / self.period_us.max(1)).max(1)
    }
}

/// The five-bar robot of Table 1 and its drive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Robot {
    /// Distance A1-A2 between the motors, m. Default 0.15 (the trajectory's centre x = 0.075 implies it).
    pub base_width: f64,
    /// Link lengths l1 (A1-A3), l2 (A2-A4), l3 (A3-A0), l4 (A4-A0), m. Default 0.5 each.
    pub link_length: [f64; 4],
    /// Link masses, kg, links 1..4. Default [4.859, 4.859, 1.423, 4.053] (Table 1).
    pub link_mass: [f64; 4],
    /// Link inertias about their centres of mass, kg m^2. Default [0.128, 0.128, 0.0327, 0.093].
    pub link_inertia: [f64; 4],
    /// Gravity along -y (vertical plane) instead of the horizontal plane. Default false.
    pub gravity: bool,
    /// Gravitational acceleration, m/s^2. Default 9.81.
    pub g: f64,
    /// Viscous joint friction, N m s/rad. Default 0.2 (paper section 5).
    pub viscous_friction: f64,
    /// Coulomb joint friction, N m. Default 0.4 (paper section 5).
    pub coulomb_friction: f64,
    /// Motor torque limit, N m, each motor: a drive's current limit (a 750 W servo, 2.4 N m rated,
    /// through a 20:1 reducer). Default 50: enough for the paper's trajectory in nominal runs (peaks
    /// of about 31 and 37 N m in the vertical plane); an unsensed wall or a 2 kg payload in the
    /// vertical plane saturate it (docs/RESULTS.md).
    pub torque_limit: f64,
    /// Whether the motors stop at `torque_limit`. false: they apply any torque asked, as the paper's
    /// simulation does (the brake stays within `torque_limit` still, and a command beyond
    /// `safety.max_command_force` is still never applied). Default true.
    pub torque_limited: bool,
    /// What the drive holds constant over a period: `torque` (the motor torques computed at the
    /// period's start, J^T u at that pose: what a drive's current loop holds) or `force` (the
    /// Cartesian force u, the torques following the pose within the period). Default `torque`.
    pub drive_hold: DriveHold,
    /// Joint damping of the controlled stop, N m s/rad (then clipped to the torque limit). Default 20.
    pub brake_damping: f64,
    /// Joint speed below which the braking robot is held, rad/s. Default 0.01.
    pub hold_speed: f64,
}

impl Default for Robot {
    fn default() -> Self {
        Robot {
            base_width: 0.15,
            link_length: [0.5; 4],
            link_mass: [4.859, 4.859, 1.423, 4.053],
            link_inertia: [0.128, 0.128, 0.0327, 0.093],
            gravity: false,
            g: 9.81,
            viscous_friction: 0.2,
            coulomb_friction: 0.4,
            torque_limit: 50.0,
            torque_limited: true,
            drive_hold: DriveHold::Torque,
            brake_damping: 20.0,
            hold_speed: 0.01,
        }
    }
}

/// What the drive holds constant over one period (`robot.drive_hold`).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum DriveHold {
    /// The motor torques of the period's start.
    #[default]
    Torque,
    /// The Cartesian force u (the torques J^T u follow the pose within the period).
    Force,
}

impl Robot {
    /// The torque each motor can give, N m (infinite when `torque_limited` is false).
    pub fn drive_limit(&self) -> f64 {
        if self.torque_limited {
            self.torque_limit
        } else {
            f64::INFINITY
        }
    }
}

/// The environment (3): f_e = -(K_e x + D_e x'), anchored at A1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Environment {
    /// True stiffness k_e per axis, N/m. Default 0.8.
    pub stiffness: [f64; 2],
    /// True damping d_e per axis, N s/m. Default 0.5.
    pub damping: [f64; 2],
}

impl Default for Environment {
    fn default() -> Self {
        Environment {
            stiffness: [0.8, 0.8],
            damping: [0.5, 0.5],
        }
    }
}

/// The desired trajectory of section 5: x_d = c + a (sin(w t), cos(w t)).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Reference {
    /// Centre, m. Default [0.075, 0.55].
    pub centre: [f64; 2],
    /// Amplitude, m. Default [0.1, 0.1].
    pub amplitude: [f64; 2],
    /// Angular rate w, rad/s. Default pi/3.
    pub angular_rate: f64,
}

impl Default for Reference {
    fn default() -> Self {
        Reference {
            centre: [0.075, 0.55],
            amplitude: [0.1, 0.1],
            angular_rate: std::f64::consts::FRAC_PI_3,
        }
    }
}

/// x_d, x_d', x_d'' at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DesiredTrajectory {
    pub x: [f64; 2],
    pub v: [f64; 2],
    pub a: [f64; 2],
}

impl Reference {
    /// The desired trajectory of section 5 at time `t`:
    /// x_d = [0.075 + 0.1 sin(pi t / 3), 0.55 + 0.1 cos(pi t / 3)] with the defaults.
    pub fn at(&self, t: f64) -> DesiredTrajectory {
        let (s, c) = (self.angular_rate * t).sin_cos();
        let (a, w) = (self.amplitude, self.angular_rate);
        DesiredTrajectory {
            x: [self.centre[0] + a[0] * s, self.centre[1] + a[1] * c],
            v: [a[0] * w * c, -a[1] * w * s],
            a: [-a[0] * w * w * s, -a[1] * w * w * c],
        }
    }
}

/// How the robust term's gain W evolves, (35)-(36).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum RobustLaw {
    /// (36) with w_ii' = 0 while |r_i| <= mu (dead zone of the proof). The `default` preset.
    FrozenInBoundaryLayer,
    /// (36) as printed: W only grows. The `paper` preset.
    Literal,
    /// Baseline: no robust term (W = 0).
    None,
    /// Baseline: discontinuous rho_i = sign_gain sign(r_i).
    Sign,
}

/// The adaptive robust admittance controller (23)-(36).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerParams {
    /// M_bar diagonal, kg. Default 0.2 (the paper's 0.02 is unstable at 1 kHz).
    pub m_bar: [f64; 2],
    /// K diagonal, 1/s. Default 3.
    pub k: [f64; 2],
    /// K_1 diagonal, 1/s. Default 15.
    pub k1: [f64; 2],
    /// Boundary layer mu of sat(r/mu), m/s. Default 0.01.
    pub mu: f64,
    /// Bound w_d of the adaptive gain, m/s^2. Default 5.
    pub w_d: f64,
    /// Adaptation rate beta_w of (36), 1/m^2. Default 100.
    pub beta_w: f64,
    /// Which law W follows. Default frozen-in-boundary-layer.
    pub robust_law: RobustLaw,
    /// Gain of the sign() baseline, m/s^2. Default 1.
    pub sign_gain: f64,
    /// Where f_d of (5) takes K_e and D_e from. Default estimated (what a real robot knows); the
    /// `paper` preset uses model (the paper's (5) as printed).
    pub desired_force: DesiredForce,
}

/// Where the desired force f_d = -(K_e x_d + D_e x_d') of (5) takes the environment from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum DesiredForce {
    /// The configured environment (`environment.stiffness`, `environment.damping`): (5) as printed.
    Model,
    /// The estimator's newest estimates.
    Estimated,
}

impl Default for ControllerParams {
    fn default() -> Self {
        ControllerParams {
            m_bar: [0.2, 0.2],
            k: [3.0, 3.0],
            k1: [15.0, 15.0],
            mu: 0.01,
            w_d: 5.0,
            beta_w: 100.0,
            robust_law: RobustLaw::FrozenInBoundaryLayer,
            sign_gain: 1.0,
            desired_force: DesiredForce::Estimated,
        }
    }
}

/// Which environment estimator runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorMethod {
    /// The projection gradient law (8)-(14).
    Gradient,
    /// Recursive least squares with forgetting, projected into the same box.
    Rls,
}

/// The environment estimator (8)-(14) and the impedance selector (21)-(22).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorParams {
    /// Estimator method. Default gradient.
    pub method: EstimatorMethod,
    /// Gradient gain Gamma for the stiffness estimate, per axis (x, y). Default [50, 5].
    pub gamma_stiffness: [f64; 2],
    /// Gradient gain Gamma for the damping estimate, per axis (x, y). Default [100, 500].
    pub gamma_damping: [f64; 2],
    /// Bounds (4) on k_e, N/m. Default [0.1, 1].
    pub stiffness_bounds: [f64; 2],
    /// Bounds (4) on d_e, N s/m. Default [0.1, 1].
    pub damping_bounds: [f64; 2],
    /// RLS forgetting factor per sample. Default 0.999.
    pub rls_forgetting: f64,
    /// RLS initial covariance (diagonal). Default 1000.
    pub rls_initial_covariance: f64,
    /// alpha_1 of (21): k_d = alpha_1 / k_hat_e, N^2/m^2. Default 10.
    pub alpha1: f64,
    /// Damping ratio zeta of (22), per axis. Default 0.707.
    pub zeta: [f64; 2],
    /// Desired mass m_d per axis, kg (not given by the paper). Default 1.
    pub m_d: [f64; 2],
}

impl Default for EstimatorParams {
    fn default() -> Self {
        EstimatorParams {
            method: EstimatorMethod::Gradient,
            gamma_stiffness: [50.0, 5.0],
            gamma_damping: [100.0, 500.0],
            stiffness_bounds: [0.1, 1.0],
            damping_bounds: [0.1, 1.0],
            rls_forgetting: 0.999,
            rls_initial_covariance: 1000.0,
            alpha1: 10.0,
            zeta: [0.707, 0.707],
            m_d: [1.0, 1.0],
        }
    }
}

/// Safety triggers and timeouts (docs/DESIGN.md, "Safety model"). Every timeout counts the executed
/// ticks of the loop that detects it (never wall-clock time read after a stall), so a stall of the
/// whole machine trips nothing while one stopped process trips after the same number of ticks.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Safety {
    /// The plant brakes after this many ms of its executed ticks without a fresh command, ms.
    /// Default 20 (20 plant ticks at 1 kHz).
    pub command_timeout_ms: u32,
    /// The plant brakes (and the other children exit) after this many ms of their executed ticks
    /// without a new supervisor heartbeat, ms. Default 75: above the few tens of ms that one stalled
    /// vCPU of a VM can take from the supervisor, below a stopped supervisor's 100 ms.
    pub heartbeat_timeout_ms: u32,
    /// The plant or the controller is hung after this many ms of the supervisor's monitor ticks
    /// without its heartbeat (for the plant: without its heartbeat or a new state), ms. Default 75,
    /// for the same reason: they share the monitor's CPU, so a stall of that CPU stalls the judge too.
    pub child_heartbeat_timeout_ms: u32,
    /// The estimator is hung (killed, then restarted) after this many ms of the monitor's ticks without
    /// its heartbeat, ms. Default 1000: the estimator runs on another CPU than the monitor, and one
    /// stalled CPU (100-160 ms seen on these VMs, up to 900 ms rehearsed by `steal:cpuN@AT+FOR`) must
    /// not cost a restart; a hung estimator costs nothing meanwhile (the controller keeps its last
    /// profile).
    pub estimator_hang_timeout_ms: u32,
    /// Children must report ready within this, ms. Default 5000.
    pub startup_timeout_ms: u32,
    /// TDE-error trigger: causal mean of |eps_i| over `tde_window_ms`, m/s^2. Default 2.5.
    pub tde_error_limit: f64,
    /// TDE-error warning level, m/s^2. Default 1.0.
    pub tde_error_warning: f64,
    /// Window of the TDE-error mean, ms. Default 10.
    pub tde_window_ms: u32,
    /// The TDE-error trigger is armed this long after start, s. Default 2.
    pub tde_arm_delay_s: f64,
    /// Adaptive-gain trigger at W_ii >= ratio w_d. Default 0.95.
    pub gain_limit_ratio: f64,
    /// Adaptive-gain warning at W_ii >= ratio w_d. Default 0.8.
    pub gain_warning_ratio: f64,
    /// Largest command force accepted by the plant, N (larger is out of range: never applied). Default 200.
    pub max_command_force: f64,
    /// A motor at its torque limit this long without a break is a warning (the drive cannot give
    /// what the controller asks; not a stop), ms. Default 100.
    pub saturation_warning_ms: u32,
    /// Window of the missed-command rate: the share of the plant's periods that ran on a stale
    /// command over the newest window, ms. Default 1000.
    pub missed_rate_window_ms: u32,
    /// A missed-command rate above this is a warning (one period in 10; re-armed once the rate falls
    /// below half of it). Default 0.1: the suite under random one-vCPU steals saw bursts up to 5.1 %
    /// in a nominal run, which is the host's noise, not a starved controller.
    pub missed_rate_warning: f64,
    /// A missed-command rate above this is a safe stop, `CommandRateLow` (one period in 4: a
    /// controller starved this much is not controlling the robot, though no streak reaches
    /// `command_timeout_ms`). Default 0.25.
    pub missed_rate_limit: f64,
    /// Estimator restarts allowed within `estimator_restart_window_s` before a safe stop. Default 3.
    pub estimator_max_restarts: u32,
    /// Window of the restart budget, s. Default 10.
    pub estimator_restart_window_s: f64,
    /// Bridge restarts allowed within `bridge_restart_window_s`; once spent, the run goes on without
    /// the bridge (it is never critical). Default 3.
    pub bridge_max_restarts: u32,
    /// Window of the bridge's restart budget, s. Default 10.
    pub bridge_restart_window_s: f64,
    /// Cycles kept for the dump written at a safe stop. Default 500.
    pub dump_cycles: u32,
    /// The real-time factors of the plant and of the supervisor's monitor, each one's executed ticks
    /// times its period against the other's (they share a CPU, so a stall of that CPU or of the
    /// machine, which pauses both, is neither's), are judged over this sliding window of wall-clock
    /// time, ms. Default 1000.
    pub real_time_window_ms: u32,
    /// Either below this over a window is a warning (once, until it is back above). Default 0.9:
    /// one of the two stopped 100 ms in a second while the other ran on is at it.
    pub real_time_warning: f64,
    /// Either below this over a window is a safe stop, `RealTimeFactorLow` or `MonitorStarved`: the
    /// plant ran less than that share of its watcher's time, or the supervisor's monitor less than
    /// that share of the plant's (a stopped or throttled process), which no deadline counted in ticks
    /// notices under `timing.overrun = "pause"`. Default 0.5; 0 disarms it.
    pub real_time_stop: f64,
}

impl Default for Safety {
    fn default() -> Self {
        Safety {
            command_timeout_ms: 20,
            heartbeat_timeout_ms: 75,
            child_heartbeat_timeout_ms: 75,
            estimator_hang_timeout_ms: 1000,
            startup_timeout_ms: 5000,
            tde_error_limit: 2.5,
            tde_error_warning: 1.0,
            tde_window_ms: 10,
            tde_arm_delay_s: 2.0,
            gain_limit_ratio: 0.95,
            gain_warning_ratio: 0.8,
            max_command_force: 200.0,
            saturation_warning_ms: 100,
            missed_rate_window_ms: 1000,
            missed_rate_warning: 0.1,
            missed_rate_limit: 0.25,
            estimator_max_restarts: 3,
            estimator_restart_window_s: 10.0,
            bridge_max_restarts: 3,
            bridge_restart_window_s: 10.0,
            dump_cycles: 500,
            real_time_window_ms: 1000,
            real_time_warning: 0.9,
            real_time_stop: 0.5,
        }
    }
}

/// Real-time set-up of the processes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Realtime {
    /// Ask for SCHED_FIFO and mlockall (without privilege: one warning, normal priority). Default true.
    pub enabled: bool,
    /// Hold the machine's idle-state exit latency at this many microseconds while the run lasts
    /// (`/dev/cpu_dma_latency`, as cyclictest does; needs root); -1 leaves the machine's setting.
    /// Default 0: an idle CPU polls instead of halting, so a timer wake-up does not pay its way
    /// back from a halted vCPU.
    pub cpu_dma_latency_us: i32,
    /// Shield the control CPU for the run's life (needs root and a cgroup v1 cpuset hierarchy;
    /// without them, one warning): every other task that may move is moved off it, every IRQ that
    /// may be steered is steered off it, and both are restored at the end, or after a crash by the
    /// next run. `--no-shield` turns it off too. Default true.
    pub shield: bool,
    /// SCHED_FIFO priority of the plant loop. Default 80.
    pub plant_priority: u8,
    /// SCHED_FIFO priority of the controller loop. Default 79.
    pub controller_priority: u8,
    /// SCHED_FIFO priority of the supervisor's monitor. Default 70.
    pub monitor_priority: u8,
    /// SCHED_FIFO priority of the estimator loop. Default 60.
    pub estimator_priority: u8,
    /// CPU of the plant loop, if pinned. Default none (placed by `auto_placement`).
    pub plant_cpu: Option<usize>,
    /// CPU of the controller loop, if pinned. Default none (placed by `auto_placement`).
    pub controller_cpu: Option<usize>,
    /// CPU of the estimator loop, if pinned. Default none (placed by `auto_placement`).
    pub estimator_cpu: Option<usize>,
    /// CPU of the supervisor's monitor, if pinned. Default none (placed by `auto_placement`).
    pub monitor_cpu: Option<usize>,
    /// CPU of the fleet bridge, if pinned. Default none (placed by `auto_placement`, with the
    /// estimator: off the control CPU). It has no priority: it never asks for SCHED_FIFO.
    pub bridge_cpu: Option<usize>,
    /// Place the loops not pinned above: the plant, the controller and the supervisor's monitor
    /// together on one CPU (the last isolated CPU the supervisor may use, if the kernel isolates any,
    /// else the last it may use), the estimator on another (the first it may use that is not
    /// isolated), where the supervisor's report and recorder threads run too. Then the controller's
    /// wake-up never crosses CPUs, and a stalled vCPU stalls every loop that watches another
    /// together: the robot pauses and nothing trips (with the monitor elsewhere, a 100 ms steal of
    /// either CPU tripped a heartbeat or hang timeout). The monitor wakes half a period after the
    /// plant (`timing.monitor_phase`) and below the pair's priorities. Default true (no effect on a
    /// one-CPU machine).
    pub auto_placement: bool,
}

impl Realtime {
    /// The SCHED_FIFO priority of a loop (`realtime.<loop>_priority`); None for a loop whose process
    /// never asks for it (the process table's `real_time`: the bridge runs at normal priority).
    pub fn priority(&self, l: Loop) -> Option<u8> {
        match l {
            Loop::Plant => Some(self.plant_priority),
            Loop::Controller => Some(self.controller_priority),
            Loop::Estimator => Some(self.estimator_priority),
            Loop::Bridge => None,
            Loop::Monitor => Some(self.monitor_priority),
        }
    }
    /// The CPU a loop is pinned to (`realtime.<loop>_cpu`).
    pub fn cpu(&self, l: Loop) -> Option<usize> {
        match l {
            Loop::Plant => self.plant_cpu,
            Loop::Controller => self.controller_cpu,
            Loop::Estimator => self.estimator_cpu,
            Loop::Bridge => self.bridge_cpu,
            Loop::Monitor => self.monitor_cpu,
        }
    }
    /// Pins a loop to a CPU.
    pub fn set_cpu(&mut self, l: Loop, cpu: Option<usize>) {
        let c = match l {
            Loop::Plant => &mut self.plant_cpu,
            Loop::Controller => &mut self.controller_cpu,
            Loop::Estimator => &mut self.estimator_cpu,
            Loop::Bridge => &mut self.bridge_cpu,
            Loop::Monitor => &mut self.monitor_cpu,
        };
        *c = cpu;
    }
    /// The CPUs the loops that share the control CPU (`processes::on_control_cpu`: the plant, the
    /// controller, the monitor) are pinned to, ascending, without repeats (empty: none pinned).
    pub fn control_cpus(&self) -> Vec<usize> {
        let mut cpus: Vec<usize> = (Loop::ALL.into_iter())
            .filter(|l| crate::processes::on_control_cpu(*l))
            .filter_map(|l| self.cpu(l))
            .collect();
        cpus.sort_unstable();
        cpus.dedup();
        cpus
    }
    /// The config field of a loop's setting `what` (`priority`, `cpu`): `realtime.plant_cpu`.
    pub fn field(l: Loop, what: &str) -> String {
        format!("realtime.{}_{what}", l.name())
    }

    /// The CPU of each loop: the pinned ones as given, the others placed by `auto_placement` over the
    /// CPUs in `allowed` (ascending), of which those in `isolated` are kept for the control CPU's loops
    /// (`processes::on_control_cpu`: the plant, the controller and the monitor).
    pub fn placement(&self, allowed: &[usize], isolated: &[usize]) -> PerLoop<Option<usize>> {
        let pinned = PerLoop::from_fn(|l| self.cpu(l));
        if !self.auto_placement || allowed.len() < 2 {
            return pinned;
        }
        let fast = allowed
            .iter()
            .rev()
            .find(|c| isolated.contains(c))
            .or(allowed.last())
            .copied();
        let slow = allowed
            .iter()
            .find(|c| !isolated.contains(c) && Some(**c) != fast)
            .or_else(|| allowed.iter().find(|c| Some(**c) != fast))
            .copied();
        PerLoop::from_fn(|l| {
            let auto = if crate::processes::on_control_cpu(l) {
                fast
            } else {
                slow
            };
            pinned[l].or(auto)
        })
    }
}

impl Default for Realtime {
    fn default() -> Self {
        Realtime {
            enabled: true,
            cpu_dma_latency_us: 0,
            shield: true,
            plant_priority: 80,
            controller_priority: 79,
            monitor_priority: 70,
            estimator_priority: 60,
            plant_cpu: None,
            controller_cpu: None,
            estimator_cpu: None,
            monitor_cpu: None,
            bridge_cpu: None,
            auto_placement: true,
        }
    }
}

/// Disturbances that act through the plant's physics, each switched on at a time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    pub payload: Option<PayloadStep>,
    pub friction: Option<FrictionStep>,
    pub wall: Option<Wall>,
    pub noise: Option<SensorNoise>,
}

/// A point mass added at the interaction point A0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PayloadStep {
    pub at_s: f64,
    pub mass_kg: f64,
}

/// Joint friction multiplied by `factor` from `at_s` on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FrictionStep {
    pub at_s: f64,
    pub factor: f64,
}

/// A stiff wall at y = `y` (the robot is pushed back when above it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    pub at_s: f64,
    /// Wall position, m. Typical 0.62.
    pub y: f64,
    /// Wall stiffness, N/m. Typical 2e4.
    pub stiffness: f64,
    /// Wall damping, N s/m (only while in contact). Typical 0.
    #[serde(default)]
    pub damping: f64,
    /// Whether the force sensor sees the wall's force.
    pub sensed: bool,
}

/// Seeded Gaussian noise on the measured force and velocity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SensorNoise {
    /// Standard deviation of the force noise, N.
    pub force_std: f64,
    /// Standard deviation of the velocity noise, m/s.
    pub velocity_std: f64,
    pub seed: u64,
}

/// Faults the supervisor injects into its own run, through real paths (signals, corrupted messages).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Faults {
    pub inject: Vec<Fault>,
}

/// One injected fault.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// When, s after arming, counted in the supervisor monitor's executed ticks (a stall of the
    /// machine does not bring a fault forward).
    pub at_s: f64,
    pub kind: FaultKind,
    /// Which process (for kill, stop): plant, controller, estimator.
    #[serde(default)]
    #[schemars(with = "Option<String>")]
    pub target: Option<Process>,
    /// Which CPU (for steal).
    #[serde(default)]
    pub cpu: Option<usize>,
    /// For a stop: continue the process (SIGCONT) after this long, s, counted on the clock of the loop
    /// that detects the stop: the plant's executed ticks for the controller, the monitor's for the
    /// plant and the estimator. Absent: stopped until the run ends. For a steal (required): how long
    /// the CPU is taken, s of wall-clock time (at most 0.9).
    #[serde(default)]
    pub for_s: Option<f64>,
}

/// What an injected fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL the target.
    Kill,
    /// SIGSTOP the target (it hangs).
    Stop,
    /// The controller publishes NaN commands from then on.
    NanCommand,
    /// A SCHED_FIFO 99 busy loop of the supervisor pinned to `cpu` for `for_s`: what a hypervisor that
    /// takes one vCPU away does to everything on it (needs a real-time run).
    Steal,
}

/// The fleet: the stack reachable over Zenoh through the bridge process (`bridge-proc`). Off by
/// default; `supervisor run --zenoh [ENDPOINT]` turns it on too.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Fleet {
    /// Start the bridge and publish the run to Zenoh. Default false.
    pub enabled: bool,
    /// The robot's name: the second part of every key (`robot-stack/<robot>/<run id>/...`); 1 to 64
    /// of A-Z, a-z, 0-9, '_' and '-'. Default: empty, which stands for the host's name (made
    /// key-safe: any other character becomes '-').
    pub robot: String,
    /// Zenoh's mode: `peer` (talks to the other peers it is told of) or `client` (through a router).
    /// Default `peer`.
    pub mode: FleetMode,
    /// Endpoints the bridge listens on (`tcp/192.168.1.20:7447`). Default: none given, which listens
    /// on `tcp/127.0.0.1:7447` (Zenoh's port, on loopback only: nothing is reachable from another
    /// machine until an endpoint says so; a second stack on one machine needs its own).
    pub listen: Vec<String>,
    /// Endpoints the bridge connects to: other stacks, a router. Default none.
    pub connect: Vec<String>,
    /// The rate states and commands are published at, Hz (decimated from the plant's rate; every
    /// profile, heartbeat, status and event goes out). Default 50.
    pub rate_hz: f64,
    /// How long the bridge still answers after the report is written (for `stack-tools fleet
    /// report`), s; the supervisor exits after it. Default 5.
    pub linger_s: f64,
    /// A Zenoh config file (JSON5) the bridge starts from, for TLS, access control and the rest of
    /// Zenoh's settings (docs/fleet-zenoh.json5 is an example); the fields above are applied over it.
    /// Read with the same care as the stack's config (no symlink, owner and mode checked). Default
    /// none.
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Who may reach the bridge (docs/ZENOH.md, "Security"): `auto` (plain TCP on loopback; past
    /// loopback, mutual TLS and Zenoh's access control, deny by default, or the bridge refuses to
    /// start), `mtls` (the same on loopback too), or `insecure-plain-tcp` (plain TCP past loopback:
    /// anyone on the network reads the run and can forge it). Default `auto`.
    pub security: FleetSecurity,
}

/// Who may reach the bridge ([`Fleet::security`]).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum FleetSecurity {
    /// Plain TCP on loopback, mutual TLS and access control past it.
    #[default]
    Auto,
    /// Mutual TLS and access control everywhere, loopback too.
    Mtls,
    /// Plain TCP allowed past loopback: readable and forgeable by anyone who reaches it.
    InsecurePlainTcp,
}

impl FleetSecurity {
    pub fn name(self) -> &'static str {
        match self {
            FleetSecurity::Auto => "auto",
            FleetSecurity::Mtls => "mtls",
            FleetSecurity::InsecurePlainTcp => "insecure-plain-tcp",
        }
    }
}

/// Zenoh's session mode.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum FleetMode {
    #[default]
    Peer,
    Client,
}

impl FleetMode {
    pub fn name(self) -> &'static str {
        match self {
            FleetMode::Peer => "peer",
            FleetMode::Client => "client",
        }
    }
}

impl Default for Fleet {
    fn default() -> Self {
        Fleet {
            enabled: false,
            robot: String::new(),
            mode: FleetMode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            rate_hz: 50.0,
            linger_s: 5.0,
            zenoh_config: None,
            security: FleetSecurity::Auto,
        }
    }
}

/// The endpoint the bridge listens on when none is given: Zenoh's port, on loopback only.
pub const FLEET_DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

impl Fleet {
    /// The robot's name: `robot`, or the host's name made key-safe.
    pub fn robot_name(&self) -> String {
        if !self.robot.is_empty() {
            return self.robot.clone();
        }
        let host = rustix::system::uname();
        let name = host.nodename().to_string_lossy().into_owned();
        key_safe(&name)
    }
}

/// `s` with every character but A-Z, a-z, 0-9, '_' and '-' made '-', cut to 64; "robot" when empty.
pub fn key_safe(s: &str) -> String {
    let t: String = s
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect();
    if t.is_empty() { "robot".into() } else { t }
}
