//! The client tools that talk to a running twin from the command line.
//!
//! - [`drive`]: `sff_twin drive`, a torque profile played into a running twin at a fixed rate;
//! - [`hz`]: `sff_twin hz`, the twin's stream seen from a real-time Rust subscriber.

use ros2_client::{Context, ContextOptions, Node, NodeName, NodeOptions};

use crate::Result;
use crate::ros::ros_err;
use crate::ros::rt::os::request_fifo_for_threads;

pub mod drive;
pub mod hz;

/// The participant and node of a command-line tool (`sff_twin hz`, `sff_twin drive`) on
/// `domain_id`: node `/sff_twin_<role>_<pid>`, without rosout; with `fifo`, the participant's
/// middleware threads under `SCHED_FIFO` at that priority where the process may.
///
/// # Errors
/// [`Error::Ros`](crate::Error::Ros) when the middleware refuses.
pub(crate) fn tool_node(domain_id: u16, role: &str, fifo: Option<i32>) -> Result<(Context, Node)> {
    let context =
        Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(ros_err)?;
    if let Some(priority) = fifo {
        let _ = request_fifo_for_threads("RustDDS", priority);
    }
    let name =
        NodeName::new("/", &format!("sff_twin_{role}_{}", std::process::id())).map_err(ros_err)?;
    let node = context
        .new_node(name, NodeOptions::new().enable_rosout(false))
        .map_err(ros_err)?;
    Ok((context, node))
}
