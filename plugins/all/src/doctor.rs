//! `wriggler doctor`: which libtorch the binary linked, and whether CUDA is usable.

use wriggler_plugin::{ToolContext, ToolError};

fn doctor_command() -> clap::Command {
    clap::Command::new("doctor").about("Report the linked libtorch and whether CUDA is usable")
}

fn run_doctor(_: &clap::ArgMatches, _: ToolContext<'_>) -> Result<(), ToolError> {
    let probe = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]).sum(tch::Kind::Float);
    println!("libtorch:     {}", env!("WRIGGLER_LIBTORCH_LIB"));
    println!("tensor check: sum(1, 2, 3) = {}", probe.double_value(&[]));
    println!(
        "cuda:         {} (devices: {})",
        tch::Cuda::is_available(),
        tch::Cuda::device_count()
    );
    println!("device:       {:?}", tch::Device::cuda_if_available());
    Ok(())
}

wriggler_plugin::register_tool!(None, doctor_command, run_doctor);
