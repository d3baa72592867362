//! The real-time side of the node.
//!
//! - [`rt_loop`]: [`RtLoop`], the thread that steps the physics on absolute deadlines;
//! - [`protocol`]: what crosses between the loop and the node (the plant, the sink, the
//!   control requests, the shared statistics);
//! - [`shadow`]: the plant of shadow mode, the state estimator fed by the real arm;
//! - [`os`]: the Linux real-time calls (`SCHED_FIFO`, affinity, absolute sleeps), shared by
//!   the loop, the node and the client tools.

pub mod os;
pub mod protocol;
pub mod rt_loop;
pub mod shadow;

pub use rt_loop::RtLoop;
