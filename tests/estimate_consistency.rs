//! Filter consistency on data the filter's own model generates (MODEL.md §7): the 4-mode
//! reduced model driven by torque pulses plus a white torque error of the density the filter
//! assumes, read by the encoders and the root strain gauge with their specified Gaussian
//! noise. With the model and every noise right, each update's NIS is `χ²(3)` and their mean
//! over `N` updates lies in the `χ²(3N)/N` 95 % band (Bar-Shalom et al., 2001, §5.4.2). A
//! filter whose `Q` were not the step's (a wrong `G`, a wrong discretisation), whose `R`
//! missed a term, or whose gain were wrong, drifts out of the band.

mod identify_common;

use identify_common::{Gauss, pulses};
use sff_twin::model::estimator::{Channel, Estimator, EstimatorSettings, Measurement, NisStats};
use sff_twin::model::{Command, Twin, TwinSettings};

const RATE: f64 = 200.0;
const DURATION: f64 = 5.0;
const TORQUE_NOISE: f64 = 0.01;

#[test]
fn the_mean_nis_lies_in_its_chi_square_band() {
    let settings = TwinSettings::default();
    let mut twin = Twin::new(&settings).unwrap();
    let h = twin.step_size();
    // The truth is the filter's model, started at the filter's start: no initial error,
    // and only the torque error as process noise.
    let filter_settings = EstimatorSettings {
        torque_noise: TORQUE_NOISE,
        rigid_acceleration_noise: [0.0; 2],
        modal_acceleration_noise: vec![0.0],
        initial_angle_std: 0.0,
        initial_speed_std: 0.0,
        initial_tip_deflection_std: 0.0,
        ..EstimatorSettings::default()
    };
    let mut ekf = Estimator::for_twin(&twin, &filter_settings).unwrap();
    let noise = filter_settings.sensors.map(|s| s.noise_std);
    let mut gauss = Gauss::new(5);
    let per_sample = (1.0 / (RATE * h)).round() as usize;
    let mut stats = NisStats::default();
    for k in 0..=(DURATION * RATE).round() as usize {
        let t = k as f64 / RATE;
        let q = twin.coordinates();
        let m = Measurement::new(t)
            .with(Channel::MotorAngle, q[0] + noise[0] * gauss.normal())
            .with(Channel::HubAngle, q[1] + noise[1] * gauss.normal())
            .with(
                Channel::RootMoment,
                twin.model().root_moment(&q[2..]) + noise[2] * gauss.normal(),
            );
        stats.push(&ekf.measure(&m).unwrap());
        let torque = pulses(t);
        ekf.input(t, torque).unwrap();
        // A white torque error of density σ_τ: held over a step h, variance σ_τ²/h.
        for _ in 0..per_sample {
            let error = TORQUE_NOISE / h.sqrt() * gauss.normal();
            twin.step(Command::Torque(torque + error)).unwrap();
        }
    }
    let [lo, hi] = stats.band_95();
    eprintln!(
        "mean NIS {:.4} over {} updates of 3 readings; 95 % band {lo:.4}..{hi:.4}; \
         {:.1} % of innovations inside their 95 % bounds",
        stats.mean(),
        stats.updates,
        100.0 * stats.share_inside_95()
    );
    assert!(
        (lo..=hi).contains(&stats.mean()),
        "mean NIS {} outside {lo}..{hi}",
        stats.mean()
    );
    assert!((0.93..=0.97).contains(&stats.share_inside_95()));
}
