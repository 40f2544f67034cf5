//! `rigcal sim-rig`: the simulated lift rig as a standalone server, for
//! firmware developers (compare the firmware's answers with the
//! simulator's) and for tests. It prints the URL it listens on, then
//! serves the rig's contract (`docs/lift-rig.md`) until Ctrl-C.

use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use rigcal_liftrig::sim::SimRig;
use rigcal_pipeline::kinds::sim_rig::{SimFault, SimRigParams};
use rigcal_pipeline::Clock;

#[derive(clap::Args)]
pub struct SimRigArgs {
    /// Address to serve on, IP:PORT (port 0: a free port, printed).
    #[arg(long, default_value = "127.0.0.1:18080")]
    pub listen: String,
    /// Travel speed, mm/s.
    #[arg(long, default_value_t = SimRigParams::default().speed_mm_s)]
    pub speed: f64,
    /// Lowest height (lower end stop), mm.
    #[arg(long, default_value_t = SimRigParams::default().height_range_mm[0])]
    pub min_mm: f64,
    /// Highest height (upper end stop), mm.
    #[arg(long, default_value_t = SimRigParams::default().height_range_mm[1])]
    pub max_mm: f64,
    /// Height at start, mm.
    #[arg(long, default_value_t = 0.0)]
    pub start_mm: f64,
    /// Standard deviation of the encoder error drawn at every stop, mm.
    #[arg(long, default_value_t = SimRigParams::default().encoder_sigma_mm)]
    pub encoder_sigma_mm: f64,
    /// Seed of the encoder error.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A scheduled fault, KIND[:key=value,...] (repeatable): no_answer,
    /// http_500, stall:at_mm=H, wrong_height[:offset_mm=D], slow[:delay_ms=T];
    /// keys after_requests=N and count=N schedule it.
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<String>,
    /// Run time per wall time (the simulated lift moves this much faster).
    #[arg(long, default_value_t = 1.0)]
    pub clock_rate: f64,
    /// Append every rig request served to this file, one JSON line each
    /// (docs/lift-rig.md).
    #[arg(long, value_name = "PATH")]
    pub request_log: Option<std::path::PathBuf>,
}

pub fn run(args: SimRigArgs) -> anyhow::Result<ExitCode> {
    let faults = args
        .faults
        .iter()
        .map(|s| SimFault::parse_spec(s).map_err(anyhow::Error::msg))
        .collect::<anyhow::Result<Vec<_>>>()
        .context("--fault")?;
    if !(args.clock_rate.is_finite() && args.clock_rate > 0.0) {
        anyhow::bail!("--clock-rate must be positive, got {}", args.clock_rate);
    }
    let params = SimRigParams {
        listen: args.listen,
        speed_mm_s: args.speed,
        height_range_mm: [args.min_mm, args.max_mm],
        start_mm: args.start_mm,
        encoder_sigma_mm: args.encoder_sigma_mm,
        seed: args.seed,
        faults,
        request_log: args.request_log,
    };
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    let rig = SimRig::start(&params, Clock::starting_now(args.clock_rate))?;
    println!("sim-rig listening on {}", rig.url());
    std::io::stdout().flush()?;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
    }
    let served = rig.requests_served();
    drop(rig);
    eprintln!("sim-rig: stopped after {served} rig requests");
    Ok(ExitCode::SUCCESS)
}
