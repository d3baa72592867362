//! Shadow mode beside an arm the twin did not simulate, live over rclpy: the full-FEM
//! exact-kinematics truth (`independent_arm`), plucked and driven by torque pulses, played by
//! `tests/peers/arm_player.py` as a robot driver and its controller would (the encoders on
//! `measured/joint_states` at 200 Hz stamped with the wall clock, the same torque on
//! `torque_cmd` at the same instants), to a twin in `twin.mode:=shadow` told the true encoder
//! noise (`sensors.{motor,hub}_angle.noise_std:=2e-4`, `resolution:=0`).
//!
//! - The right arm (the default arm), 62 s: the published tip deflection's RMS error under 10 %
//!   of the true RMS after the first second, the truth within 3σ in at least 95 % of the
//!   estimates, and no `mismatch` after the first second.
//! - The same arm with a payload 50 % off what the twin is told: `mismatch` within 3 s of the
//!   first torque pulse, and held in at least 90 % of the estimates from then to the end.

mod common;
mod identify_common;
mod independent_arm;
mod node_support;

use std::io::Write;
use std::path::{Path, PathBuf};

use common::{Bench, ensure_rclpy, secs};
use independent_arm::{Pulses, Sample, Truth};
use node_support::*;
use serde_json::Value;
use sff_twin::model::ArmParams;

/// The player's stamps: the wall clock.
const EPOCH: &str = "wall";

/// Seconds of motion played.
const RIGHT_SECONDS: f64 = 62.0;
const CHANGED_SECONDS: f64 = 20.0;

/// The truth of `arm` for `seconds`, written as the player's CSV.
fn truth_csv(arm: &ArmParams, seconds: f64, name: &str) -> (Vec<Sample>, Pulses, PathBuf) {
    let pulses = Pulses::new(1.0, 2.5, seconds, 5);
    let mut truth = Truth::new(arm, independent_arm::QUICK_ELEMENTS, 11);
    let samples: Vec<Sample> = (0..(seconds * independent_arm::RATE).round() as usize)
        .map(|_| truth.next(&|t| pulses.torque(t)))
        .collect();
    let path = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("arm_{name}_{}.csv", std::process::id()));
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    writeln!(f, "t_s,torque_nm,motor_angle_rad,hub_angle_rad").unwrap();
    for s in &samples {
        writeln!(f, "{},{},{},{}", s.t, s.torque, s.motor_read, s.hub_read).unwrap();
    }
    f.flush().unwrap();
    (samples, pulses, path)
}

/// One estimate as the player kept it: stamp less the epoch, tip deflection, its standard
/// deviation, agreement.
struct Row {
    t: f64,
    tip: f64,
    std: f64,
    agreement: u8,
}

/// Plays `csv` to a shadow twin and returns the estimates it published.
fn play(csv: &Path, seconds: f64) -> Vec<Row> {
    let rclpy = ensure_rclpy().expect("rclpy");
    let bench = Bench::new(rclpy);
    let _shadow = start_twin(
        &bench,
        &[
            "-p",
            "twin.mode:=shadow",
            "-p",
            "sensors.motor_angle.noise_std:=2e-4",
            "-p",
            "sensors.hub_angle.noise_std:=2e-4",
            "-p",
            "sensors.motor_angle.resolution:=0.0",
            "-p",
            "sensors.hub_angle.resolution:=0.0",
        ],
    );
    let out = csv.with_extension("json");
    let (csv_arg, out_arg) = (csv.to_string_lossy(), out.to_string_lossy());
    let max = format!("{}", seconds + 60.0);
    let mut p = bench.peer(
        "arm_player.py",
        &[
            "--truth",
            csv_arg.as_ref(),
            "--out",
            out_arg.as_ref(),
            "--epoch",
            EPOCH,
            "--max-seconds",
            &max,
        ],
    );
    let playing = p.expect_event("playing", secs(40.0));
    eprintln!("{playing}");
    let done = p.expect_event("done", secs(seconds + 30.0));
    p.expect_success(secs(10.0));
    eprintln!("{done}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let _ = std::fs::remove_file(&out);
    let _ = std::fs::remove_file(csv);
    v["estimates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| Row {
            t: num(&r[0]),
            tip: num(&r[1]),
            std: num(&r[2]),
            agreement: num(&r[3]) as u8,
        })
        .collect()
}

/// The true tip deflection at `t`, linear between the 200 Hz samples (the estimates are
/// published on the twin's physics grid, not always on a sample: the error of the
/// interpolation, `ω²A h²/8` ≈ 2e-5 m for the link's ringing, is a tenth of the estimate's
/// standard deviation).
fn tip_at(truth: &[Sample], t: f64) -> Option<f64> {
    let x = t * independent_arm::RATE;
    let k = x.floor();
    if k < 0.0 {
        return None;
    }
    let (a, b) = (truth.get(k as usize)?, truth.get(k as usize + 1)?);
    let f = x - k;
    Some(a.tip + f * (b.tip - a.tip))
}

#[test]
fn the_right_arm_is_tracked_and_never_a_mismatch_and_a_wrong_payload_is_one_that_holds() {
    if ensure_rclpy().is_none() {
        return;
    }
    let (truth, _, csv) = truth_csv(&ArmParams::default(), RIGHT_SECONDS, "right");
    let rows = play(&csv, RIGHT_SECONDS);
    let after: Vec<(&Row, f64)> = rows
        .iter()
        .filter(|r| r.t >= 1.0)
        .filter_map(|r| tip_at(&truth, r.t).map(|w| (r, w)))
        .collect();
    assert!(
        after.len() as f64 > 0.9 * (RIGHT_SECONDS - 1.0) * 200.0,
        "{} estimates after the first second",
        after.len()
    );
    let rms = |f: &dyn Fn(&(&Row, f64)) -> f64| {
        (after.iter().map(|x| f(x).powi(2)).sum::<f64>() / after.len() as f64).sqrt()
    };
    let error = rms(&|(r, w)| r.tip - w);
    let true_rms = rms(&|(_, w)| *w);
    let inside = after
        .iter()
        .filter(|(r, w)| (r.tip - w).abs() <= 3.0 * r.std)
        .count() as f64
        / after.len() as f64;
    let mismatched = after.iter().filter(|(r, _)| r.agreement == 2).count();
    let suspect = after.iter().filter(|(r, _)| r.agreement == 1).count();
    eprintln!(
        "right arm: {} estimates after 1 s, tip RMS error {error:.3e} m of {true_rms:.3e} m \
         ({:.2} %), truth within 3σ in {:.1} %, suspect in {suspect}, mismatch in {mismatched}",
        after.len(),
        100.0 * error / true_rms,
        100.0 * inside
    );
    assert!(error < 0.1 * true_rms, "{error} of {true_rms}");
    assert!(inside >= 0.95, "{inside}");
    assert_eq!(mismatched, 0, "mismatch on the right arm");

    let changed = ArmParams {
        payload_mass: 0.25,
        ..ArmParams::default()
    };
    let (_, pulses, csv) = truth_csv(&changed, CHANGED_SECONDS, "light");
    let rows = play(&csv, CHANGED_SECONDS);
    let first_pulse = pulses.first();
    let first = rows
        .iter()
        .find(|r| r.t >= first_pulse && r.agreement == 2)
        .map(|r| r.t);
    let delay = first.map_or(f64::INFINITY, |t| t - first_pulse);
    let from: Vec<&Row> = rows
        .iter()
        .filter(|r| first.is_some_and(|t| r.t >= t))
        .collect();
    let held = from.iter().filter(|r| r.agreement == 2).count() as f64 / from.len().max(1) as f64;
    eprintln!(
        "payload 0.25 kg, told 0.5 kg: mismatch {delay:.3} s after the first pulse, held in \
         {:.1} % of the {} estimates from then on",
        100.0 * held,
        from.len()
    );
    assert!(delay <= 3.0, "mismatch after {delay} s");
    assert!(held >= 0.9, "held in {held}");
}
