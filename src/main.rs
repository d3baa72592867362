//! The `sff_twin` binary: the ROS 2 node and the offline tools.

fn main() -> anyhow::Result<()> {
    Ok(())
}
