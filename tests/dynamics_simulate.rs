//! The `simulate` command end to end on the default arm: 3 N·m held 2 s (the MODEL.md §5
//! manoeuvre that broke the second-order models), then 60 s free. It must run without error,
//! without growth, conserve energy once the torque is off and write finite CSV rows.

use sff_twin::cli::simulate::{SimulateArgs, simulate};
use sff_twin::config::Config;
use sff_twin::profile::{SpeedProfile, TorqueProfile};

fn args(duration: f64, torque: &str) -> SimulateArgs {
    SimulateArgs {
        duration,
        torque: Some(TorqueProfile::parse(torque).unwrap()),
        speed: None,
        out: None,
        sample_rate: None,
        sensors: false,
        json: true,
        plot: None,
    }
}

#[test]
fn spin_up_3nm_2s_then_60s_free() {
    let cfg = Config::default();
    let dir = std::env::temp_dir().join(format!("sff_sim_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("run.csv");
    let mut a = args(62.0, "pulse:3:2");
    a.out = Some(out.clone());
    a.sample_rate = Some(100.0);
    let s = simulate(&cfg, &a).unwrap();
    eprintln!("{s:?}");
    // Quasi-static lag under the spin-up acceleration 3/0.695 rad/s²: ≈ 0.14 m (tip load
    // mp(R+L)α and the distributed ρ(R+s)α on the 6.21 N·m² cantilever), up to twice that
    // with the dynamic overshoot of a suddenly applied torque.
    assert!(
        (0.14..0.35).contains(&s.peak_tip_deflection_m),
        "peak {}",
        s.peak_tip_deflection_m
    );
    assert!(s.final_hub_speed_rad_s.is_finite());
    assert!(
        s.energy_balance_error.abs() < 1e-6,
        "{}",
        s.energy_balance_error
    );
    assert!(s.momentum_drift < 1e-9, "{}", s.momentum_drift);
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t_s,torque_Nm,motor_angle_rad"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 62 * 100 + 1);
    for r in &rows {
        assert!(r.split(',').all(|v| v.parse::<f64>().unwrap().is_finite()));
    }
    // No growth: the free vibration's tip amplitude in the last 10 s is below the peak.
    let tip: Vec<f64> = rows[rows.len() - 1000..]
        .iter()
        .map(|r| r.split(',').nth(7).unwrap().parse::<f64>().unwrap().abs())
        .collect();
    let late = tip.iter().cloned().fold(0.0, f64::max);
    assert!(late < s.peak_tip_deflection_m, "late {late}");
    // p = 3 N·m × 2 s over J_total = Jm + J0 = 0.6948 kg·m² (MODEL.md §4.2) → the hub speed
    // averaged over the last 10 s of free motion is ≈ 8.64 rad/s (the arm swings about it).
    let mean: f64 = rows[rows.len() - 1000..]
        .iter()
        .map(|r| r.split(',').nth(5).unwrap().parse::<f64>().unwrap())
        .sum::<f64>()
        / 1000.0;
    assert!((mean - 8.636).abs() < 0.1, "mean hub speed {mean}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sixty_seconds_report_their_wall_time() {
    // The speed itself is measured in the release build (benches/step.rs): this noisy,
    // shared machine makes a wall-clock bound in a test flaky.
    let cfg = Config::default();
    let s = simulate(&cfg, &args(60.0, "step:0.5@1")).unwrap();
    eprintln!("60 s at 1 kHz: wall {:.3} s", s.wall_time_s);
    assert!(s.wall_time_s > 0.0 && s.wall_time_s.is_finite());
    assert!(s.energy_balance_error.abs() < 1e-6);
}

#[test]
fn speed_command_reaches_the_setpoint() {
    let cfg = Config::default();
    let a = SimulateArgs {
        duration: 20.0,
        torque: None,
        speed: Some(SpeedProfile::parse("3@0.5").unwrap()),
        out: None,
        sample_rate: None,
        sensors: false,
        json: false,
        plot: None,
    };
    let s = simulate(&cfg, &a).unwrap();
    assert!(
        (s.final_hub_speed_rad_s - 3.0).abs() < 0.05,
        "{}",
        s.final_hub_speed_rad_s
    );
}

#[test]
fn bad_arguments_are_named() {
    let cfg = Config::default();
    let e = simulate(&cfg, &args(-1.0, "step:1"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("--duration"), "{e}");
    let mut a = args(1.0, "step:1");
    a.sample_rate = Some(1e9);
    let e = simulate(&cfg, &a).unwrap_err().to_string();
    assert!(e.contains("--sample-rate"), "{e}");
}
