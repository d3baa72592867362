//! The `natural_frequencies` topic: the spectrum at the current hub speed, published at start,
//! after each hub-speed move beyond `frequencies.republish_step`, and at least every second.
//!
//! The hub speed is polled every `FREQUENCY_POLL` (50 ms); a solve runs on a blocking thread at
//! normal priority, never on the loop or an I/O worker, and its answer is not kept in the cache
//! (the measured speed never comes again).

use std::sync::Arc;
use std::time::Duration;

use ros2_client::Publisher;

use crate::model::{Boundary, Centrifugal};
use crate::ros::msgs::{GetNaturalFrequenciesRequest, Header, NaturalFrequencies};
use crate::ros::params::LiveConfig;
use crate::ros::record::{Stream, Tap};
use crate::ros::rt::os::monotonic_ns;
use crate::ros::rt::protocol::Stats;
use crate::ros::services::{Frequencies, Query, lower_priority};
use crate::ros::state::stamp_of;

/// How often the publisher looks at the hub speed.
const FREQUENCY_POLL: Duration = Duration::from_millis(50);

/// Longest interval between two `natural_frequencies` messages [ns].
const FREQUENCY_MAX_INTERVAL_NS: i64 = 1_000_000_000;

/// Publishes `natural_frequencies` on `publisher` (and to the recording's `tap`) for as long
/// as the task runs.
pub(crate) async fn publish(
    f: Arc<Frequencies>,
    live: Arc<LiveConfig>,
    st: Arc<Stats>,
    tap: Option<Tap>,
    publisher: Publisher<NaturalFrequencies>,
) {
    let mut last: Option<(f64, i64)> = None;
    let mut tick = tokio::time::interval(FREQUENCY_POLL);
    loop {
        tick.tick().await;
        let cfg = live.snapshot();
        let speed = st.hub_rate();
        let now = monotonic_ns();
        let due = match last {
            None => true,
            Some((w, t)) => {
                (speed - w).abs() > cfg.frequencies.republish_step
                    || now - t >= FREQUENCY_MAX_INTERVAL_NS
            }
        };
        if !due || !speed.is_finite() {
            continue;
        }
        last = Some((speed, now));
        let q = Query {
            hub_speed: speed,
            boundary: Boundary::FreeMotor,
            centrifugal: Centrifugal::from_softening(cfg.model.softening),
            modes: cfg.model.modes,
        };
        let f2 = f.clone();
        let cfg2 = cfg.clone();
        let spectrum = tokio::task::spawn_blocking(move || {
            lower_priority();
            f2.spectrum_once(&cfg2, &q)
        })
        .await;
        match spectrum {
            Ok(Ok(s)) => {
                let msg = NaturalFrequencies {
                    header: Header {
                        stamp: stamp_of(st.sim_time()),
                        frame_id: cfg.names.link_frame.clone(),
                    },
                    hub_speed: speed,
                    boundary: GetNaturalFrequenciesRequest::BOUNDARY_FREE_MOTOR,
                    softening: q.centrifugal.softening(),
                    stable: s.stable,
                    frequencies_hz: s.frequencies_hz.clone(),
                };
                if let Some(tap) = &tap {
                    tap.record(Stream::NaturalFrequencies, msg.header.stamp, &msg);
                }
                if let Err(e) = publisher.publish(msg) {
                    log::warn!("natural_frequencies: not published: {e:?}");
                }
            }
            Ok(Err(e)) => log::warn!("natural_frequencies at {speed} rad/s: {e}"),
            Err(e) => log::warn!("natural_frequencies: {e}"),
        }
    }
}
