//! The `sff_twin` binary: the ROS 2 node (the default command) and the offline tools.

fn main() -> std::process::ExitCode {
    sff_twin::cli::main()
}
