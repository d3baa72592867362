//! The node's services, as plain functions of their request and the twin's state: the
//! natural-frequency answer (blocking and possibly slow, so the node runs it on a worker, never
//! on the real-time loop; cached per request), and `set_torque`, `reset`, `pause` and `step`,
//! which hand a request to the loop and answer with what it took. `serve` runs one server.

use std::collections::HashMap;
use std::pin::pin;
use std::sync::atomic::Ordering;
use std::sync::mpsc::sync_channel;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures::StreamExt;
use ros2_client::Server;

use crate::config::{Config, TwinMode};
use crate::model::MAX_MODES;
use crate::model::{ArmParams, Boundary, Centrifugal, ModelError, Spectrum};
use crate::ros::commands::{Commands, Rejected, send_control};
use crate::ros::msgs::{
    GetNaturalFrequenciesRequest as Req, GetNaturalFrequenciesResponse, SetBoolRequest,
    SetBoolResponse, SetTorqueRequest, SetTorqueResponse, StepRequest, StepResponse,
    TriggerResponse,
};
use crate::ros::rt::os::request_normal;
use crate::ros::rt::protocol::{Control, Hold, Stats};

/// The frequency computation: the same front the CLI's `frequencies` command uses, so the
/// service and `sff_twin frequencies --json` agree for the same request.
pub type Solver = dyn Fn(&Config, f64, Boundary, Centrifugal, usize) -> Result<Spectrum, ModelError>
    + Send
    + Sync;

/// Everything that decides an answer: the speed's bits, the boundary, the centrifugal model,
/// the mode count and the model's parameters (a payload change makes a new key).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Key {
    speed_bits: u64,
    boundary: Boundary,
    centrifugal: Centrifugal,
    modes: usize,
    elements: usize,
    arm_bits: [u64; 9],
}

impl Key {
    fn of(cfg: &Config, q: &Query) -> Self {
        Self {
            speed_bits: q.hub_speed.to_bits(),
            boundary: q.boundary,
            centrifugal: q.centrifugal,
            modes: q.modes,
            elements: cfg.model.elements,
            arm_bits: arm_bits(&cfg.arm),
        }
    }
}

fn arm_bits(a: &ArmParams) -> [u64; 9] {
    [
        a.link_length,
        a.flexural_rigidity,
        a.mass_per_length,
        a.hub_radius,
        a.hub_inertia,
        a.motor_inertia,
        a.joint_stiffness,
        a.payload_mass,
        a.payload_inertia,
    ]
    .map(f64::to_bits)
}

/// Entries kept before the cache starts over (a sweep over speeds must not grow it forever).
const CACHE_CAPACITY: usize = 4096;

/// Cached natural-frequency answers.
pub struct Frequencies {
    solver: Box<Solver>,
    cache: Mutex<HashMap<Key, Arc<Spectrum>>>,
}

impl std::fmt::Debug for Frequencies {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Frequencies").finish_non_exhaustive()
    }
}

/// A decoded, checked frequency request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Query {
    /// Hub speed [rad/s].
    pub hub_speed: f64,
    /// Drive-side boundary.
    pub boundary: Boundary,
    /// Centrifugal model.
    pub centrifugal: Centrifugal,
    /// Flexible modes asked for.
    pub modes: usize,
}

/// Decodes a request against the configuration and the loop's live figures.
///
/// `use_current_speed` takes the commanded speed in speed mode, else the current hub speed.
///
/// # Errors
/// The reason, for an unknown boundary or model code, a mode count above [`MAX_MODES`], or a
/// non-finite speed.
pub fn decode(cfg: &Config, req: &Req, stats: &Stats) -> Result<Query, String> {
    let boundary = match req.boundary {
        Req::BOUNDARY_FREE_MOTOR => Boundary::FreeMotor,
        Req::BOUNDARY_LOCKED_MOTOR => Boundary::LockedMotor,
        Req::BOUNDARY_LOCKED_HUB => Boundary::LockedHub,
        other => {
            return Err(format!(
                "unknown boundary {other}: allowed 0 (BOUNDARY_FREE_MOTOR), 1 \
                 (BOUNDARY_LOCKED_MOTOR), 2 (BOUNDARY_LOCKED_HUB)"
            ));
        }
    };
    let centrifugal = match req.centrifugal_model {
        Req::MODEL_CONFIGURED => Centrifugal::from_softening(cfg.model.softening),
        Req::MODEL_STIFFENING => Centrifugal::Stiffening,
        Req::MODEL_STIFFENING_SOFTENING => Centrifugal::StiffeningSoftening,
        other => {
            return Err(format!(
                "unknown centrifugal_model {other}: allowed 0 (MODEL_CONFIGURED), 1 \
                 (MODEL_STIFFENING), 2 (MODEL_STIFFENING_SOFTENING)"
            ));
        }
    };
    let modes = match req.num_modes {
        0 => cfg.model.modes,
        n if n as usize <= MAX_MODES => n as usize,
        n => return Err(format!("num_modes: allowed 0 to {MAX_MODES}, got {n}")),
    };
    let hub_speed = if req.use_current_speed {
        stats.speed_setpoint().unwrap_or_else(|| stats.hub_rate())
    } else {
        req.hub_speed
    };
    if !hub_speed.is_finite() {
        return Err(format!("hub_speed must be finite, got {hub_speed}"));
    }
    Ok(Query {
        hub_speed,
        boundary,
        centrifugal,
        modes,
    })
}

impl Frequencies {
    /// A cache in front of `solver`.
    pub fn new(solver: Box<Solver>) -> Self {
        Self {
            solver,
            cache: Mutex::new(HashMap::new()),
        }
    }

    /// The spectrum for `q` under `cfg`, from the cache when it has been asked before.
    ///
    /// # Errors
    /// The solver's refusal (e.g. an absurd speed), as text.
    pub fn spectrum(&self, cfg: &Config, q: &Query) -> Result<Arc<Spectrum>, String> {
        self.spectrum_kept(cfg, q, true)
    }

    /// As [`Frequencies::spectrum`], but a solved answer is not kept: for the live hub speed
    /// (the `natural_frequencies` topic, `use_current_speed` in torque mode), whose exact
    /// value never comes again, so that keeping it would only fill the cache with answers
    /// never asked for twice (in a long fast-mode run, up to its capacity).
    ///
    /// # Errors
    /// The solver's refusal, as text.
    pub fn spectrum_once(&self, cfg: &Config, q: &Query) -> Result<Arc<Spectrum>, String> {
        self.spectrum_kept(cfg, q, false)
    }

    fn spectrum_kept(&self, cfg: &Config, q: &Query, keep: bool) -> Result<Arc<Spectrum>, String> {
        let key = Key::of(cfg, q);
        if let Some(hit) = self.lock().get(&key) {
            return Ok(hit.clone());
        }
        let s = Arc::new(
            (self.solver)(cfg, q.hub_speed, q.boundary, q.centrifugal, q.modes)
                .map_err(|e| e.to_string())?,
        );
        if keep {
            let mut cache = self.lock();
            if cache.len() >= CACHE_CAPACITY {
                cache.clear();
            }
            cache.insert(key, s.clone());
        }
        Ok(s)
    }

    /// Number of answers kept.
    #[cfg(test)]
    fn cached(&self) -> usize {
        self.lock().len()
    }

    /// Whether [`Frequencies::answer`] can answer `req` without solving anything (both of its
    /// spectra are cached, or the request is refused on decoding), so that it can be called
    /// where blocking for a solve would not be acceptable.
    pub fn answers_at_once(&self, cfg: &Config, req: &Req, stats: &Stats) -> bool {
        let Ok(q) = decode(cfg, req, stats) else {
            return true;
        };
        let cache = self.lock();
        [q.hub_speed, 0.0]
            .iter()
            .all(|&hub_speed| cache.contains_key(&Key::of(cfg, &Query { hub_speed, ..q })))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<Key, Arc<Spectrum>>> {
        self.cache.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The service's answer to `req` (blocking: call it off the real-time loop).
    pub fn answer(&self, cfg: &Config, req: &Req, stats: &Stats) -> GetNaturalFrequenciesResponse {
        let fail = |message: String, hub_speed: f64| GetNaturalFrequenciesResponse {
            success: false,
            message,
            hub_speed,
            ..Default::default()
        };
        let refused = |m: String, hub_speed: f64| {
            stats.rejected_requests.fetch_add(1, Ordering::Relaxed);
            fail(m, hub_speed)
        };
        let q = match decode(cfg, req, stats) {
            Ok(q) => q,
            Err(m) => return refused(m, req.hub_speed),
        };
        // The measured hub speed never comes again; a speed set-point does.
        let live = if req.use_current_speed && stats.speed_setpoint().is_none() {
            Self::spectrum_once
        } else {
            Self::spectrum
        };
        let rotating = match live(self, cfg, &q) {
            Ok(s) => s,
            Err(m) => return refused(m, q.hub_speed),
        };
        let still = match self.spectrum(
            cfg,
            &Query {
                hub_speed: 0.0,
                ..q
            },
        ) {
            Ok(s) => s,
            Err(m) => return fail(m, q.hub_speed),
        };
        GetNaturalFrequenciesResponse {
            success: true,
            message: if rotating.stable {
                String::new()
            } else {
                format!(
                    "unstable (buckling/divergence) at hub speed {} rad/s",
                    q.hub_speed
                )
            },
            hub_speed: q.hub_speed,
            stable: rotating.stable,
            frequencies_hz: rotating.frequencies_hz.clone(),
            nonrotating_frequencies_hz: still.frequencies_hz.clone(),
            model: q.centrifugal.name().to_string(),
        }
    }
}

/// Most physics steps one `step` call may ask for (1000 s of simulation at 1 kHz).
pub const MAX_STEPS_PER_CALL: u32 = 1_000_000;

/// Returns a blocking-pool thread to normal scheduling before a long computation: blocking
/// threads are started by the real-time I/O workers and inherit their `SCHED_FIFO`.
pub(crate) fn lower_priority() {
    // Leaving real-time scheduling is never refused.
    let _ = request_normal();
}

/// Serves one service: each request answered by `handle` (which may await), errors logged.
pub(crate) async fn serve<Req, Resp, F, Fut>(
    server: Server<Req, Resp>,
    what: &'static str,
    handle: F,
) where
    Req: ros2_client::Message + Clone + 'static,
    Resp: ros2_client::Message + 'static,
    F: Fn(Req) -> Fut,
    Fut: std::future::Future<Output = Resp>,
{
    let mut requests = pin!(server.receive_request_stream());
    while let Some(r) = requests.next().await {
        match r {
            Ok((id, req)) => {
                let resp = handle(req).await;
                if let Err(e) = server.async_send_response(id, resp).await {
                    log::warn!("{what}: response not sent: {e:?}");
                }
            }
            Err(e) => log::warn!("{what}: bad request: {e:?}"),
        }
    }
}

/// `get_natural_frequencies`: a cached answer (or a refusal) at once; a solve on a blocking
/// thread at normal priority, so that it never holds up an I/O worker.
pub(crate) async fn get_natural_frequencies(
    f: Arc<Frequencies>,
    cfg: Config,
    stats: Arc<Stats>,
    req: Req,
) -> GetNaturalFrequenciesResponse {
    if f.answers_at_once(&cfg, &req, &stats) {
        return f.answer(&cfg, &req, &stats);
    }
    tokio::task::spawn_blocking(move || {
        lower_priority();
        f.answer(&cfg, &req, &stats)
    })
    .await
    .unwrap_or_else(|e| GetNaturalFrequenciesResponse {
        success: false,
        message: format!("frequency computation failed: {e}"),
        ..Default::default()
    })
}

/// `set_torque`: a torque held for `duration` s (0: until the next command), through the
/// same validation and saturation as the command topics.
pub(crate) fn set_torque<M>(c: &Commands<M>, req: &SetTorqueRequest) -> SetTorqueResponse {
    if !(req.duration.is_finite() && req.duration >= 0.0) {
        c.reject(
            "set_torque",
            Rejected::NonFinite {
                what: "duration",
                value: req.duration,
            },
        );
        return SetTorqueResponse {
            success: false,
            message: format!("duration: allowed finite, >= 0 s, got {}", req.duration),
        };
    }
    let hold = if req.duration == 0.0 {
        Hold::UntilNext
    } else {
        Hold::For(req.duration)
    };
    match c.torque("set_torque", req.torque, hold) {
        Ok((applied, saturated)) => SetTorqueResponse {
            success: true,
            message: match (saturated, req.duration) {
                (true, d) if d > 0.0 => format!(
                    "torque {} N·m saturated to {applied} N·m, held {d} s",
                    req.torque
                ),
                (true, _) => format!(
                    "torque {} N·m saturated to {applied} N·m, held until the next \
                 command",
                    req.torque
                ),
                (false, d) if d > 0.0 => format!("{applied} N·m held {d} s"),
                (false, _) => {
                    format!("{applied} N·m held until the next command")
                }
            },
        },
        Err(message) => SetTorqueResponse {
            success: false,
            message,
        },
    }
}

/// `reset`: back to rest, commands cleared; time keeps running.
pub(crate) fn reset<M>(c: &Commands<M>) -> TriggerResponse {
    let ok = send_control(&c.ctl, Control::Reset);
    let t = c.stats.sim_time();
    let shadow = c.live.snapshot().mode == TwinMode::Shadow;
    TriggerResponse {
        success: ok,
        message: if ok && shadow {
            format!(
                "estimate reset at t = {t} s: the filter starts again from rest with its \
                 initial uncertainty and converges on the next measurements"
            )
        } else if ok {
            format!("reset to rest at t = {t} s")
        } else {
            "the real-time loop is not accepting requests".into()
        },
    }
}

/// `pause`: `data: true` pauses, `false` resumes.
/// Why shadow mode refuses `pause` and `step`: the twin follows the real arm's clock.
const SHADOW_HAS_NO_PAUSE: &str = "twin.mode is shadow: the twin follows the real arm in the \
     arm's time and cannot pause or step it; reset restarts the estimate";

pub(crate) fn pause<M>(c: &Commands<M>, req: &SetBoolRequest) -> SetBoolResponse {
    if c.live.snapshot().mode == TwinMode::Shadow {
        c.stats.rejected_requests.fetch_add(1, Ordering::Relaxed);
        return SetBoolResponse {
            success: false,
            message: SHADOW_HAS_NO_PAUSE.into(),
        };
    }
    let ok = send_control(&c.ctl, Control::Pause(req.data));
    SetBoolResponse {
        success: ok,
        message: match (ok, req.data) {
            (true, true) => "paused".into(),
            (true, false) => "running".into(),
            (false, _) => "the real-time loop is not accepting requests".into(),
        },
    }
}

/// `step`: while paused, exactly `steps` physics steps (at most [`MAX_STEPS_PER_CALL`]); the
/// answer waits on a blocking thread for the loop's reply.
pub(crate) async fn step<M>(c: &Commands<M>, req: &StepRequest) -> StepResponse {
    let st = &c.stats;
    if c.live.snapshot().mode == TwinMode::Shadow {
        st.rejected_requests.fetch_add(1, Ordering::Relaxed);
        return StepResponse {
            success: false,
            message: SHADOW_HAS_NO_PAUSE.into(),
            sim_time: st.sim_time(),
        };
    }
    if req.steps > MAX_STEPS_PER_CALL {
        st.rejected_requests.fetch_add(1, Ordering::Relaxed);
        return StepResponse {
            success: false,
            message: format!(
                "steps: allowed 0 to {MAX_STEPS_PER_CALL}, got {}",
                req.steps
            ),
            sim_time: st.sim_time(),
        };
    }
    let (reply_tx, reply_rx) = sync_channel(1);
    if !send_control(
        &c.ctl,
        Control::Step {
            steps: req.steps,
            reply: reply_tx,
        },
    ) {
        return StepResponse {
            success: false,
            message: "the real-time loop is not accepting requests".into(),
            sim_time: st.sim_time(),
        };
    }
    let answer =
        tokio::task::spawn_blocking(move || reply_rx.recv_timeout(Duration::from_secs(600))).await;
    match answer {
        Ok(Ok(Ok(t))) => StepResponse {
            success: true,
            message: format!("{} steps taken", req.steps),
            sim_time: t,
        },
        Ok(Ok(Err(message))) => StepResponse {
            success: false,
            message,
            sim_time: st.sim_time(),
        },
        _ => StepResponse {
            success: false,
            message: "the real-time loop did not answer".into(),
            sim_time: st.sim_time(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Method;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// A solver with a closed form, counting its calls: `f_i = (i + 1)·(1 + Ω²/100)` Hz.
    fn counting() -> (Frequencies, Arc<AtomicUsize>) {
        let calls = Arc::new(AtomicUsize::new(0));
        let c2 = calls.clone();
        let f = Frequencies::new(Box::new(move |_cfg, w, b, c, n| {
            c2.fetch_add(1, Ordering::SeqCst);
            if w.abs() > 1e4 {
                return Err(ModelError::InvalidParameter {
                    name: "hub_speed",
                    range: "-1e4 to 1e4",
                    value: w,
                });
            }
            Ok(Spectrum {
                hub_speed_rad_s: w,
                boundary: b,
                centrifugal: c,
                method: Method::Fem { elements: 40 },
                stable: true,
                frequencies_hz: (0..n)
                    .map(|i| (i + 1) as f64 * (1.0 + w * w / 100.0))
                    .collect(),
            })
        }));
        (f, calls)
    }

    fn req(speed: f64) -> Req {
        Req {
            hub_speed: speed,
            ..Default::default()
        }
    }

    #[test]
    fn answers_and_caches_per_request() {
        let (f, calls) = counting();
        let cfg = Config::default();
        let stats = Stats::default();
        let a = f.answer(&cfg, &req(10.0), &stats);
        assert!(a.success, "{}", a.message);
        assert_eq!(a.frequencies_hz, vec![2.0, 4.0, 6.0, 8.0]);
        assert_eq!(a.nonrotating_frequencies_hz, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(a.model, "stiffening");
        assert_eq!(calls.load(Ordering::SeqCst), 2);
        let again = f.answer(&cfg, &req(10.0), &stats);
        assert_eq!(again, a);
        assert_eq!(
            calls.load(Ordering::SeqCst),
            2,
            "second answer from the cache"
        );
        // A payload change is a different model: not answered from the cache.
        let mut heavier = cfg.clone();
        heavier.arm.payload_mass = 1.0;
        f.answer(&heavier, &req(10.0), &stats);
        assert_eq!(calls.load(Ordering::SeqCst), 4);
    }

    #[test]
    fn live_speed_answers_are_not_kept() {
        let (f, calls) = counting();
        let cfg = Config::default();
        let q = |w: f64| Query {
            hub_speed: w,
            boundary: Boundary::FreeMotor,
            centrifugal: Centrifugal::Stiffening,
            modes: 4,
        };
        // The live speed of the topic: a new value each time, none kept.
        for k in 0..100 {
            f.spectrum_once(&cfg, &q(1.0 + 1e-3 * f64::from(k)))
                .expect("solved");
        }
        assert_eq!(f.cached(), 0);
        assert_eq!(calls.load(Ordering::SeqCst), 100);
        // What was kept is still served from the cache.
        f.spectrum(&cfg, &q(2.0)).expect("solved");
        f.spectrum_once(&cfg, &q(2.0)).expect("cached");
        assert_eq!(calls.load(Ordering::SeqCst), 101);
        assert_eq!(f.cached(), 1);
    }

    #[test]
    fn answers_at_once_only_what_needs_no_solve() {
        let (f, calls) = counting();
        let cfg = Config::default();
        let stats = Stats::default();
        assert!(
            !f.answers_at_once(&cfg, &req(10.0), &stats),
            "nothing cached yet"
        );
        // Only the speed-0 spectrum cached: the rotating one still needs a solve.
        f.answer(&cfg, &req(0.0), &stats);
        assert!(!f.answers_at_once(&cfg, &req(10.0), &stats));
        f.answer(&cfg, &req(10.0), &stats);
        assert!(f.answers_at_once(&cfg, &req(10.0), &stats));
        let mut heavier = cfg.clone();
        heavier.arm.payload_mass = 1.0;
        assert!(
            !f.answers_at_once(&heavier, &req(10.0), &stats),
            "another model"
        );
        // A refusal is immediate: decoding fails before any solve.
        assert!(f.answers_at_once(&cfg, &req(f64::NAN), &stats));
        assert_eq!(calls.load(Ordering::SeqCst), 2, "asking never solves");
    }

    #[test]
    fn bad_requests_fail_with_a_reason() {
        let (f, _) = counting();
        let cfg = Config::default();
        let stats = Stats::default();
        let a = f.answer(&cfg, &req(f64::NAN), &stats);
        assert!(!a.success && a.message.contains("finite"), "{}", a.message);
        let a = f.answer(&cfg, &req(1e9), &stats);
        assert!(
            !a.success && a.message.contains("hub_speed"),
            "{}",
            a.message
        );
        let a = f.answer(
            &cfg,
            &Req {
                boundary: 7,
                ..req(1.0)
            },
            &stats,
        );
        assert!(
            !a.success && a.message.contains("unknown boundary 7"),
            "{}",
            a.message
        );
        let a = f.answer(
            &cfg,
            &Req {
                centrifugal_model: 3,
                ..req(1.0)
            },
            &stats,
        );
        assert!(!a.success && a.message.contains("centrifugal_model 3"));
        let a = f.answer(
            &cfg,
            &Req {
                num_modes: 99,
                ..req(1.0)
            },
            &stats,
        );
        assert!(!a.success && a.message.contains("num_modes"));
        // Each refusal is counted for /diagnostics: NaN, absurd speed, boundary, model, modes.
        assert_eq!(stats.rejected_requests.load(Ordering::Relaxed), 5);
    }

    /// The path of an indefinite pencil (MODEL.md §4.2: "unstable (buckling/divergence) at this
    /// speed"). With R ≥ 0 the softened pencil of a valid arm stays definite (MODEL.md, note
    /// from the implementation), so no real arm reaches it; a solver that reports it must still
    /// give a successful, finite answer that says so, and not count as a refused request.
    #[test]
    fn an_unstable_spectrum_is_answered_as_unstable_not_refused() {
        let f = Frequencies::new(Box::new(|_cfg, w, b, c, _n| {
            Ok(Spectrum {
                hub_speed_rad_s: w,
                boundary: b,
                centrifugal: c,
                method: Method::Fem { elements: 40 },
                // Above 50 rad/s the lowest mode's ω² has crossed zero and is left out.
                stable: w.abs() <= 50.0,
                frequencies_hz: if w.abs() <= 50.0 {
                    vec![1.0, 2.0]
                } else {
                    vec![2.0]
                },
            })
        }));
        let cfg = Config::default();
        let stats = Stats::default();
        let a = f.answer(&cfg, &req(80.0), &stats);
        assert!(a.success, "{}", a.message);
        assert!(!a.stable);
        assert!(
            a.message.contains("unstable") && a.message.contains("80"),
            "{}",
            a.message
        );
        assert_eq!(a.frequencies_hz, vec![2.0]);
        assert_eq!(a.nonrotating_frequencies_hz, vec![1.0, 2.0]);
        assert_eq!(stats.rejected_requests.load(Ordering::Relaxed), 0);
        let b = f.answer(&cfg, &req(10.0), &stats);
        assert!(b.stable && b.message.is_empty(), "{}", b.message);
    }

    #[test]
    fn current_speed_is_the_setpoint_in_speed_mode_else_the_hub_rate() {
        let (f, _) = counting();
        let cfg = Config::default();
        let stats = Stats::default();
        stats
            .hub_rate_bits
            .store(3.0_f64.to_bits(), Ordering::Relaxed);
        let cur = Req {
            use_current_speed: true,
            ..req(99.0)
        };
        assert_eq!(f.answer(&cfg, &cur, &stats).hub_speed, 3.0);
        stats
            .speed_setpoint_bits
            .store(5.0_f64.to_bits(), Ordering::Relaxed);
        stats.speed_mode.store(true, Ordering::Relaxed);
        assert_eq!(f.answer(&cfg, &cur, &stats).hub_speed, 5.0);
        let soft = Req {
            centrifugal_model: Req::MODEL_STIFFENING_SOFTENING,
            ..req(0.0)
        };
        assert_eq!(f.answer(&cfg, &soft, &stats).model, "stiffening+softening");
    }
}
