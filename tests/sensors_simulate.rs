//! `simulate --sensors`: the simulated sensors' columns against the physics they measure and
//! against their own specification (MODEL.md §7, `src/model/sensors.rs`).
//!
//! Exact sensors (no noise, bias, quantization or delay, sampled at every row) must report the
//! state's angles, the root moment `EI w''(0)` of the modal coordinates (and, with the arm in
//! uniform acceleration, the moment of the link's d'Alembert loads about the root), and a tip
//! acceleration that the second difference of the tip's path approaches at second order.
//! Noisy sensors must show their noise's spread, their bias in the mean, their quantization
//! step, their delay and their rate, and repeat with their seed. The state columns must not
//! change with `--sensors`. A wrong sign, a wrong frame, a sample of the wrong time or a
//! dropped noise term fails one of these.

use std::path::{Path, PathBuf};

use sff_twin::cli::simulate::{SENSOR_COLUMNS, SimulateArgs, simulate};
use sff_twin::config::Config;
use sff_twin::model::{ReducedModel, SensorSpec};
use sff_twin::profile::TorqueProfile;

/// A CSV as `simulate --out` writes it.
struct Csv {
    text: String,
    names: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Csv {
    fn col(&self, name: &str) -> Vec<f64> {
        let k = self
            .names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.names));
        self.rows.iter().map(|r| r[k]).collect()
    }
}

fn scratch(tag: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("sensors_simulate_{}_{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("run.csv")
}

/// `simulate` of `torque` for `duration` s, sampled at `rate` Hz, with or without the sensors.
fn run(cfg: &Config, torque: &str, duration: f64, rate: f64, sensors: bool, tag: &str) -> Csv {
    let out = scratch(tag);
    let args = SimulateArgs {
        duration,
        torque: Some(TorqueProfile::parse(torque).unwrap()),
        speed: None,
        out: Some(out.clone()),
        sample_rate: Some(rate),
        sensors,
        json: false,
        plot: None,
    };
    simulate(cfg, &args).unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    std::fs::remove_dir_all(out.parent().unwrap()).unwrap();
    let mut lines = text.lines();
    let names = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
        .collect();
    Csv { text, names, rows }
}

/// The default configuration with every sensor exact and sampled at every physics step.
fn exact_sensors(mut cfg: Config) -> Config {
    let exact = SensorSpec::exact(cfg.sim.physics_rate_hz);
    cfg.sensors.motor_angle = exact;
    cfg.sensors.hub_angle = exact;
    cfg.sensors.root_moment = exact;
    cfg.sensors.tip_acceleration = exact;
    cfg
}

/// Every sensor as `spec` (the rate at least the physics rate unless `spec` says otherwise).
fn all_sensors(mut cfg: Config, spec: SensorSpec) -> Config {
    cfg.sensors.motor_angle = spec;
    cfg.sensors.hub_angle = spec;
    cfg.sensors.root_moment = spec;
    cfg.sensors.tip_acceleration = spec;
    cfg
}

const TIP: [&str; 2] = [SENSOR_COLUMNS[3], SENSOR_COLUMNS[4]];

#[test]
fn exact_sensors_read_the_state_and_the_root_moment_and_leave_the_state_columns_alone() {
    let cfg = exact_sensors(Config::default());
    let with = run(&cfg, "pulse:0.5:0.1", 2.0, 200.0, true, "exact");
    let without = run(&cfg, "pulse:0.5:0.1", 2.0, 200.0, false, "plain");
    // The state columns are the same to the byte, the sensor columns come after them.
    let n = without.names.len();
    assert_eq!(with.names[n..], SENSOR_COLUMNS.map(String::from));
    assert_eq!(with.rows.len(), without.rows.len());
    for (a, b) in with.text.lines().zip(without.text.lines()) {
        let cut: Vec<&str> = a.split(',').take(n).collect();
        assert_eq!(cut.join(","), b);
    }
    assert_eq!(
        with.col("motor_angle_meas_rad"),
        with.col("motor_angle_rad")
    );
    assert_eq!(with.col("hub_angle_meas_rad"), with.col("hub_angle_rad"));
    // EI w''(0) of the row's modal coordinates, the CSV's numbers read back exactly.
    let model = ReducedModel::new(&cfg.arm, cfg.model.modes, cfg.model.elements).unwrap();
    let zs: Vec<Vec<f64>> = (1..=cfg.model.modes)
        .map(|i| with.col(&format!("z{i}_sqrtkg")))
        .collect();
    let moment = with.col("root_moment_meas_Nm");
    let mut peak = 0.0_f64;
    for (k, m) in moment.iter().enumerate() {
        let z: Vec<f64> = zs.iter().map(|c| c[k]).collect();
        assert_eq!(*m, model.root_moment(&z), "row {k}");
        peak = peak.max(m.abs());
    }
    eprintln!("peak root moment of the 0.5 N·m pulse: {peak:.4} N·m");
    assert!(peak > 0.05, "the pulse bends the link: {peak}");
}

#[test]
fn the_root_moment_under_uniform_acceleration_is_that_of_the_d_alembert_loads() {
    // A constant torque τ with the vibration damped out: the arm turns at α = τ/(Jm + J0)
    // and the link carries its d'Alembert loads, −ρα(R + s) along it, −mp α(R + L) and the
    // couple −Jp α at the tip. Their moment about the root is
    // M0 = −α [ρ(R L²/2 + L³/3) + mp(R + L) L + Jp] (a static tip force P in +w gives P L).
    // The centrifugal terms stay below 1e-3 of it in the 1.5 s (hub speed ≤ 0.45 rad/s).
    let mut cfg = exact_sensors(Config::default());
    cfg.damping.link_damping_ratio = 0.5;
    cfg.damping.joint_damping = 1.0;
    let tau = 0.2;
    let a = cfg.arm;
    let (r, l, rho) = (a.hub_radius, a.link_length, a.mass_per_length);
    let j0 = a.hub_inertia
        + rho * ((r + l).powi(3) - r.powi(3)) / 3.0
        + a.payload_mass * (r + l).powi(2)
        + a.payload_inertia;
    let alpha = tau / (a.motor_inertia + j0);
    let expected = -alpha
        * (rho * (r * l * l / 2.0 + l.powi(3) / 3.0)
            + a.payload_mass * (r + l) * l
            + a.payload_inertia);
    let mut errors = Vec::new();
    for modes in [2, 4, 8] {
        cfg.model.modes = modes;
        let csv = run(&cfg, &format!("step:{tau}"), 1.5, 100.0, true, "accel");
        let m0 = *csv.col("root_moment_meas_Nm").last().unwrap();
        let error = (m0 / expected - 1.0).abs();
        eprintln!(
            "{modes} modes: M0 = {m0:.6} N·m, d'Alembert {expected:.6} N·m, error {error:.2e}"
        );
        errors.push(error);
    }
    // The modal truncation error of a curvature falls with the modes kept: measured 3.3e-2,
    // 1.3e-3 and 1.1e-4 at 2, 4 and 8 modes (about tenfold per doubling).
    assert!(errors[2] < errors[1] && errors[1] < errors[0], "{errors:?}");
    assert!(errors[1] < 3e-3 && errors[2] < 3e-4, "{errors:?}");
}

/// The largest difference between the tip accelerometer's two axes and the second central
/// difference of the tip's base-frame path, turned into the tip frame (by θ + w'(L)), over
/// the free vibration after the pulse (rows from 0.3 s on), and the largest reading there.
fn tip_difference_error(csv: &Csv, h: f64) -> (f64, f64) {
    let (t, x, y) = (csv.col("t_s"), csv.col("tip_x_m"), csv.col("tip_y_m"));
    let (th, slope) = (csv.col("hub_angle_rad"), csv.col("tip_slope_rad"));
    let (at, an) = (csv.col(TIP[0]), csv.col(TIP[1]));
    let (mut err, mut peak) = (0.0_f64, 0.0_f64);
    for k in 1..t.len() - 1 {
        if t[k] < 0.3 {
            continue;
        }
        let ax = (x[k + 1] - 2.0 * x[k] + x[k - 1]) / (h * h);
        let ay = (y[k + 1] - 2.0 * y[k] + y[k - 1]) / (h * h);
        let (sn, cs) = (th[k] + slope[k]).sin_cos();
        let (ft, fnorm) = (cs * ax + sn * ay, -sn * ax + cs * ay);
        err = err.max((ft - at[k]).abs()).max((fnorm - an[k]).abs());
        peak = peak.max(at[k].abs()).max(an[k].abs());
    }
    (err, peak)
}

#[test]
fn the_tip_acceleration_is_the_second_difference_of_the_tip_path_at_second_order() {
    // Free vibration after a 0.1 s pulse (no torque change inside the compared window: the
    // accelerometer reads the acceleration just before a change). The second difference errs
    // by h²/12 of the fourth derivative: halving h quarters the difference.
    let mut cfg = Config::default();
    cfg.sim.physics_rate_hz = 4000.0;
    let cfg = exact_sensors(cfg);
    let fine = run(&cfg, "pulse:0.5:0.1", 1.0, 4000.0, true, "fd_fine");
    let coarse = run(&cfg, "pulse:0.5:0.1", 1.0, 2000.0, true, "fd_coarse");
    let (e_fine, peak) = tip_difference_error(&fine, 1.0 / 4000.0);
    let (e_coarse, _) = tip_difference_error(&coarse, 1.0 / 2000.0);
    let order = (e_coarse / e_fine).log2();
    eprintln!(
        "tip acceleration vs second difference: {e_coarse:.3e} (h = 0.5 ms), {e_fine:.3e} \
         (h = 0.25 ms) of a peak {peak:.3} m/s²: order {order:.2}"
    );
    assert!((1.7..2.3).contains(&order), "order {order}");
    assert!(e_fine < 1e-2 * peak, "{e_fine} of {peak}");
}

#[test]
fn noise_has_its_spread_and_the_bias_shows_in_the_mean() {
    let (sigma, bias) = (0.01, 0.05);
    let exact = run(
        &exact_sensors(Config::default()),
        "pulse:0.5:0.1",
        10.0,
        1000.0,
        true,
        "noise_exact",
    );
    let noisy_cfg = all_sensors(
        Config::default(),
        SensorSpec {
            noise_std: sigma,
            bias,
            ..SensorSpec::exact(1000.0)
        },
    );
    let noisy = run(&noisy_cfg, "pulse:0.5:0.1", 10.0, 1000.0, true, "noise");
    for column in SENSOR_COLUMNS {
        let e: Vec<f64> = noisy
            .col(column)
            .iter()
            .zip(exact.col(column))
            .map(|(a, b)| a - b)
            .collect();
        let n = e.len() as f64;
        let mean = e.iter().sum::<f64>() / n;
        let var = e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        // (n − 1) s²/σ² is χ² with n − 1 degrees of freedom: mean n − 1, spread √(2(n − 1)).
        // Six spreads (a false alarm below 1e-8); the mean of n draws spreads σ/√n.
        let chi_bound = 6.0 * (2.0 / (n - 1.0)).sqrt();
        eprintln!(
            "{column}: mean {mean:.5} (bias {bias}), std {:.5} (σ {sigma}), n {n}",
            var.sqrt()
        );
        assert!(
            (var / sigma.powi(2) - 1.0).abs() < chi_bound,
            "{column}: {var}"
        );
        assert!(
            (mean - bias).abs() < 6.0 * sigma / n.sqrt(),
            "{column}: {mean}"
        );
    }
}

#[test]
fn quantized_readings_are_multiples_of_the_resolution_nearest_the_value() {
    let res = 1e-3;
    let cfg = all_sensors(
        Config::default(),
        SensorSpec {
            resolution: res,
            ..SensorSpec::exact(1000.0)
        },
    );
    let q = run(&cfg, "pulse:0.5:0.1", 2.0, 200.0, true, "quant");
    let exact = run(
        &exact_sensors(Config::default()),
        "pulse:0.5:0.1",
        2.0,
        200.0,
        true,
        "quant_exact",
    );
    for column in SENSOR_COLUMNS {
        let mut steps = std::collections::BTreeSet::new();
        for (v, x) in q.col(column).iter().zip(exact.col(column)) {
            let k = v / res;
            assert!((k - k.round()).abs() < 1e-6, "{column}: {v}");
            assert!(
                (v - x).abs() <= 0.5 * res * (1.0 + 1e-9),
                "{column}: {v} for {x}"
            );
            steps.insert(k.round() as i64);
        }
        assert!(
            steps.len() > 3,
            "{column} moves over several steps: {steps:?}"
        );
    }
}

#[test]
fn a_delay_shifts_the_series_and_a_slow_sensor_holds_its_samples() {
    // 200 Hz rows: a 20 ms delay is four rows; a 50 Hz sensor takes every fourth row.
    let exact = run(
        &exact_sensors(Config::default()),
        "pulse:0.5:0.1",
        1.0,
        200.0,
        true,
        "d0",
    );
    let late = run(
        &all_sensors(
            Config::default(),
            SensorSpec {
                delay_s: 0.02,
                ..SensorSpec::exact(1000.0)
            },
        ),
        "pulse:0.5:0.1",
        1.0,
        200.0,
        true,
        "delayed",
    );
    let slow = run(
        &all_sensors(Config::default(), SensorSpec::exact(50.0)),
        "pulse:0.5:0.1",
        1.0,
        200.0,
        true,
        "slow",
    );
    for column in SENSOR_COLUMNS {
        let (x, d, s) = (exact.col(column), late.col(column), slow.col(column));
        let scale = x.iter().fold(1e-6_f64, |m, v| m.max(v.abs()));
        for k in 0..x.len() {
            // Before the delay reaches back to the first row, the first value.
            let want = x[k.saturating_sub(4)];
            assert!(
                (d[k] - want).abs() <= 1e-9 * scale,
                "{column} row {k}: {} vs {want}",
                d[k]
            );
            assert_eq!(s[k], x[4 * (k / 4)], "{column} row {k}");
        }
        assert!(x.windows(2).any(|w| w[0] != w[1]), "{column} moves");
    }
}

#[test]
fn the_seed_repeats_the_noise_bit_for_bit_and_another_seed_does_not() {
    let mut cfg = Config::default();
    let a = run(&cfg, "pulse:0.5:0.1", 1.0, 200.0, true, "seed_a");
    let b = run(&cfg, "pulse:0.5:0.1", 1.0, 200.0, true, "seed_b");
    assert_eq!(a.text, b.text);
    cfg.sensors.seed = 1;
    let c = run(&cfg, "pulse:0.5:0.1", 1.0, 200.0, true, "seed_c");
    for column in SENSOR_COLUMNS {
        assert_ne!(a.col(column), c.col(column), "{column}");
    }
    assert_eq!(
        a.col("tip_x_m"),
        c.col("tip_x_m"),
        "the seed moves no state"
    );
}

#[test]
fn the_command_line_flag_adds_the_columns_and_needs_a_file() {
    let out = scratch("cli");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_sff_twin"))
        .args(["simulate", "--duration", "0.1", "--sensors", "--out"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.lines()
            .next()
            .unwrap()
            .ends_with(&SENSOR_COLUMNS.join(",")),
        "{text}"
    );
    std::fs::remove_dir_all(out.parent().unwrap()).unwrap();
    let refused = std::process::Command::new(env!("CARGO_BIN_EXE_sff_twin"))
        .args(["simulate", "--duration", "0.1", "--sensors"])
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(2));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("--out"), "{err}");
}
