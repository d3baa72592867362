//! The mismatch verdict on an arm the twin did not simulate (see `independent_arm`).

mod identify_common;
mod independent_arm;

use independent_arm::{Follower, Pulses, Sample, Truth};
use sff_twin::model::ArmParams;
use sff_twin::model::estimator::{Agreement, MismatchTest, NisMonitor};

/// The phase of the motion a sample is in: a pulse on, the 1 s after one, or quiet.
fn phase(p: &Pulses, t: f64) -> usize {
    if p.on(t) {
        0
    } else if (1..=200).any(|k| p.on(t - k as f64 * 0.005)) {
        1
    } else {
        2
    }
}

const PHASES: [&str; 3] = ["pulse on", "1 s after", "quiet"];

#[derive(Default, Clone, Copy)]
struct Acc {
    n: f64,
    nis: f64,
    /// Per channel: Σ u, Σ u², Σ u·u_prev of the normalised innovation `u = ν/√S_ii`.
    u: [[f64; 3]; 2],
    over: f64,
}

/// Runs `seconds` of `arm` under `pulses`, printing the innovation's statistics by phase.
fn diagnose(what: &str, samples: &[Sample], pulses: &Pulses) {
    let mut f = Follower::new(NisMonitor::new(MismatchTest::default()));
    let mut acc = [Acc::default(); 3];
    let mut prev = [0.0; 2];
    let mut tip_err = (0.0, 0.0);
    let mut mismatches = 0usize;
    let mut counted = 0usize;
    for s in samples {
        let (inn, agreement, tip, _) = f.take(s);
        if s.t < 1.0 {
            continue;
        }
        counted += 1;
        if matches!(agreement, Agreement::Mismatch { .. }) {
            mismatches += 1;
        }
        tip_err.0 += (tip - s.tip).powi(2);
        tip_err.1 += s.tip.powi(2);
        let a = &mut acc[phase(pulses, s.t)];
        a.n += 1.0;
        a.nis += inn.nis;
        if f.monitor.window_nis() > f.monitor.bound() {
            a.over += 1.0;
        }
        for c in 0..2 {
            let u = inn.values[c] / inn.covariance[c][c].sqrt();
            a.u[c][0] += u;
            a.u[c][1] += u * u;
            a.u[c][2] += u * prev[c];
            prev[c] = u;
        }
    }
    eprintln!(
        "{what}: tip RMS error {:.2} % of the true RMS; mismatch in {:.1} % of the estimates after 1 s",
        100.0 * (tip_err.0 / tip_err.1).sqrt(),
        100.0 * mismatches as f64 / counted as f64
    );
    for (a, name) in acc.iter().zip(PHASES) {
        if a.n == 0.0 {
            continue;
        }
        let ch = |c: usize| {
            let mean = a.u[c][0] / a.n;
            let var = a.u[c][1] / a.n;
            let lag1 = a.u[c][2] / a.u[c][1];
            format!("mean {mean:+.2} E[u²] {var:.2} lag-1 {lag1:+.2}")
        };
        eprintln!(
            "  {name:>10} ({:5.0} updates): NIS/m {:.2}; window over bound {:.0} %; motor {}; hub {}",
            a.n,
            a.nis / a.n / 2.0,
            100.0 * a.over / a.n,
            ch(0),
            ch(1)
        );
    }
}

/// What the innovations hold on the right arm and on changed ones (run with `--ignored
/// --nocapture` after [`store_truths`]; its figures are in the monitor's docs).
#[test]
#[ignore = "a diagnosis printed for the docs, on the stored truths"]
fn diagnosis_of_the_innovations_on_independent_arms() {
    let pulses = Pulses::new(1.0, 2.5, 3600.0, 5);
    let seconds: f64 = std::env::var("VERDICT_SECONDS").map_or(40.0, |s| s.parse().unwrap());
    for name in ["right", "payload_x1.5", "payload_x0.5", "joint_x0.5"] {
        let path = stored(name);
        if !path.exists() {
            continue;
        }
        let samples = independent_arm::load(&path, 11);
        let n = samples.len().min((seconds * 200.0) as usize);
        diagnose(name, &samples[..n], &pulses);
    }
}

/// Where the stored truths are (`target/tmp/verdict_truth`).
fn truth_dir() -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("verdict_truth");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The arms of the measurements: the right one and changed ones, by name.
fn arm_named(name: &str) -> ArmParams {
    let right = ArmParams::default();
    match name {
        "right" => right,
        "payload_x0.5" => ArmParams {
            payload_mass: 0.25,
            ..right
        },
        "payload_x0.75" => ArmParams {
            payload_mass: 0.375,
            ..right
        },
        "payload_x1.25" => ArmParams {
            payload_mass: 0.625,
            ..right
        },
        "payload_x1.5" => ArmParams {
            payload_mass: 0.75,
            ..right
        },
        "payload_x2" => ArmParams {
            payload_mass: 1.0,
            ..right
        },
        "joint_x0.5" => ArmParams {
            joint_stiffness: 25.0,
            ..right
        },
        "joint_x0.75" => ArmParams {
            joint_stiffness: 37.5,
            ..right
        },
        "joint_x0.25" => ArmParams {
            joint_stiffness: 12.5,
            ..right
        },
        other => panic!("no arm {other}"),
    }
}

/// The FEM elements of the stored truths the measurements read (`VERDICT_ELEMENTS`, default
/// 10).
fn stored_elements() -> usize {
    std::env::var("VERDICT_ELEMENTS").map_or(independent_arm::ELEMENTS, |s| s.parse().unwrap())
}

/// The stored truth of arm `name`.
fn stored(name: &str) -> std::path::PathBuf {
    truth_dir().join(format!("{name}_{}.bin", stored_elements()))
}

/// Stores the truths named in `VERDICT_TRUTHS` (`name:seconds,...`) for the measurements, on
/// `VERDICT_ELEMENTS` elements.
#[test]
#[ignore = "writes the truths the measurements below read; minutes per minute of motion"]
fn store_truths() {
    let list = std::env::var("VERDICT_TRUTHS").unwrap_or_default();
    for item in list.split(',').filter(|s| !s.is_empty()) {
        let (name, seconds) = item.split_once(':').unwrap();
        let seconds: f64 = seconds.parse().unwrap();
        let pulses = Pulses::new(1.0, 2.5, seconds, 5);
        let path = stored(name);
        let started = std::time::Instant::now();
        independent_arm::store(&path, &arm_named(name), stored_elements(), &pulses, seconds);
        eprintln!("{name}: {seconds} s in {:?}", started.elapsed());
    }
}

/// The first mismatch at or after `from` and the share of the agreements from it to the end
/// that are mismatches.
fn detection(run: &[(f64, Agreement)], from: f64) -> (f64, f64) {
    let Some(first) = run
        .iter()
        .position(|(t, a)| *t >= from && matches!(a, Agreement::Mismatch { .. }))
    else {
        return (f64::INFINITY, 0.0);
    };
    let held = run[first..]
        .iter()
        .filter(|(_, a)| matches!(a, Agreement::Mismatch { .. }))
        .count() as f64
        / (run.len() - first) as f64;
    (run[first].0 - from, held)
}

/// The agreements of the default test over `samples`.
fn judge(samples: &[Sample]) -> Vec<(f64, Agreement)> {
    let mut f = Follower::new(NisMonitor::new(MismatchTest::default()));
    samples.iter().map(|s| (s.t, f.take(s).1)).collect()
}

/// The quick truth of `arm` for `seconds` under the pulses of the measurements.
fn quick_truth(arm: &ArmParams, seconds: f64) -> Vec<Sample> {
    let pulses = Pulses::new(1.0, 2.5, seconds, 5);
    let mut truth = Truth::new(arm, independent_arm::QUICK_ELEMENTS, 11);
    (0..(seconds * 200.0).round() as usize)
        .map(|_| truth.next(&|t| pulses.torque(t)))
        .collect()
}

/// In CI: the right arm is no mismatch after the first second; a payload 50 % off either way
/// and a joint of half the stiffness are one within 3 s of the first pulse (at 1 s), held in at
/// least 90 % of the updates from then on.
#[test]
fn the_right_arm_never_trips_the_test_and_a_changed_one_does_within_3_s_and_holds() {
    let right = quick_truth(&ArmParams::default(), 12.0);
    let run = judge(&right);
    let after: Vec<_> = run.iter().filter(|(t, _)| *t >= 1.0).collect();
    let mismatched = after
        .iter()
        .filter(|(_, a)| matches!(a, Agreement::Mismatch { .. }))
        .count();
    eprintln!(
        "right arm: mismatch in {mismatched} of {} updates",
        after.len()
    );
    assert_eq!(mismatched, 0);
    for name in ["payload_x0.5", "payload_x1.5", "joint_x0.5"] {
        let run = judge(&quick_truth(&arm_named(name), 6.0));
        let (delay, held) = detection(&run, 1.0);
        eprintln!(
            "{name}: mismatch {delay:.3} s after the first pulse, held in {:.1} %",
            100.0 * held
        );
        assert!(
            delay <= 3.0 && held >= 0.9,
            "{name}: {delay} s, held {held}"
        );
    }
}

/// The false-alarm rate on the stored right arm (`store_truths`), over `VERDICT_SEEDS` noise
/// realisations of its first `VERDICT_UNTIL` s of motion (all by default; the pulse train's
/// energy builds up, and past about 3 min the tip rings at 10–30 cm): mismatches and
/// suspicions after the first second of each, with the times the mismatches began.
#[test]
#[ignore = "a measurement for the docs, on the stored truths"]
fn false_alarms_per_hour_of_motion() {
    let seeds: u64 = std::env::var("VERDICT_SEEDS").map_or(4, |s| s.parse().unwrap());
    let path = stored("right");
    let mut hours = 0.0;
    let (mut mismatches, mut suspicions, mut most) = (0u64, 0u64, 0.0f64);
    let until: f64 = std::env::var("VERDICT_UNTIL").map_or(f64::INFINITY, |s| s.parse().unwrap());
    for seed in 0..seeds {
        let mut samples = independent_arm::load(&path, 100 + seed);
        samples.retain(|s| s.t < until);
        let mut f = Follower::new(NisMonitor::new(MismatchTest::default()));
        let mut began = Vec::new();
        let mut suspect = false;
        for s in &samples {
            let a = f.take(s).1;
            if s.t < 1.0 {
                continue;
            }
            most = most.max(f.monitor.evidence());
            let now = !matches!(a, Agreement::Consistent);
            if now && !suspect {
                suspicions += 1;
            }
            suspect = now;
            if let Agreement::Mismatch { since } = a
                && f.monitor.mismatches() > began.len() as u64
            {
                began.push((seed, since, s.t));
            }
        }
        mismatches += f.monitor.mismatches();
        eprintln!("seed {seed}: mismatches (seed, since, at) {began:?}");
        hours += (samples.len() as f64 / 200.0 - 1.0) / 3600.0;
    }
    eprintln!(
        "{:.3} h of motion ({seeds} noise realisations of {:.0} s): {mismatches} mismatches, \
         {suspicions} suspicions; the most evidence {most:.1} nats of {}",
        hours,
        hours * 3600.0 / seeds as f64 + 1.0,
        MismatchTest::default().evidence
    );
}

/// The detection delay against the size of the change, on the stored changed arms.
#[test]
#[ignore = "a measurement for the docs, on the stored truths"]
fn detection_delay_against_the_change() {
    eprintln!("| arm | first mismatch after the first pulse | held from then on |");
    for name in [
        "payload_x0.5",
        "payload_x0.75",
        "payload_x1.25",
        "payload_x1.5",
        "payload_x2",
        "joint_x0.25",
        "joint_x0.5",
        "joint_x0.75",
    ] {
        let path = stored(name);
        if !path.exists() {
            continue;
        }
        for seed in [11, 12, 13] {
            let samples = independent_arm::load(&path, seed);
            let run = judge(&samples);
            let (delay, held) = detection(&run, 1.0);
            eprintln!(
                "| {name} (seed {seed}, {:.0} s) | {delay:.3} s | {:.1} % |",
                samples.len() as f64 / 200.0,
                100.0 * held
            );
        }
    }
}
