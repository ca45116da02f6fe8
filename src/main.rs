//! `trellis`: the command-line front end. Thin by design: argument parsing, progress bars and
//! error reporting; the work is in the `trellis-sim` and `trellis-tracker` libraries.
use anyhow::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod cli;
mod demo;
mod dev;
mod import;

#[derive(Parser)]
#[command(
    name = "trellis",
    version,
    about = "Fully automatic optical motion capture: simulate, track, score."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scene into a sequence folder (observations/ for trackers, truth/ apart).
    Simulate(cli::SimulateArgs),
    /// Build a sequence folder from one's own 2D detections (CSV), calibration and marker set.
    Import(import::ImportArgs),
    /// Label every detection of a sequence with its marker (or FA) and solve the pose.
    Track(cli::TrackArgs),
    /// Score a tracking result against a sequence's truth.
    Score(cli::ScoreArgs),
    /// Marker speed and acceleration percentiles of a C3D or BVH file or a sequence.
    Stats(cli::StatsArgs),
    /// Sweep cameras × frame rates × seeds × trackers: simulate, track, score; tables and a
    /// regression check.
    Bench(cli::BenchArgs),
    /// The paper's scenario end to end: simulate, track with the MHT and with I = J = 1, score.
    ///
    /// Also draws the paper's figures from this run (camera views and hypotheses at a frame
    /// where they disagree, the trellis of hypothesis paths) and a small accuracy-against-cameras
    /// sweep, into DIR/figures/ as SVG and PNG.
    Demo(demo::DemoArgs),
    /// Developer tools: look inside tracking runs with the simulator's truth beside them.
    ///
    /// Not listed by `trellis --help` (users never need them); docs/dev-tools.md shows a use
    /// of each.
    #[command(hide = true)]
    Dev(dev::DevArgs),
}

/// Restores the default action of SIGPIPE (the Rust runtime ignores it, so `println!` to a
/// closed pipe — `trellis stats X | head -1` — would panic): the process then ends quietly,
/// as other command-line tools do, when its reader goes away.
fn default_sigpipe() {
    // SAFETY: setting a signal's disposition to the default before any other thread runs.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// On SIGINT or SIGTERM: removes every folder under construction and exits with 128 + the
/// signal's number, leaving no output folder and no partial one. Commits are refused from the
/// first pass on, but the work goes on meanwhile and may recreate a folder it writes into (a
/// loaded machine delays it), so the folders are cleared again every 50 ms until two passes
/// running find nothing (at most 2 s).
fn clean_up_on_interrupt() {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
        return;
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            trellis_model::sequence::remove_staged();
            let start = std::time::Instant::now();
            let mut clean = 0;
            while clean < 2 && start.elapsed() < std::time::Duration::from_secs(2) {
                std::thread::sleep(std::time::Duration::from_millis(50));
                clean = if trellis_model::sequence::remove_staged() == 0 {
                    clean + 1
                } else {
                    0
                };
            }
            eprintln!("interrupted; removed the output under construction");
            std::process::exit(128 + sig);
        }
    });
}

fn main() -> ExitCode {
    default_sigpipe();
    clean_up_on_interrupt();
    let cli = Cli::parse();
    let result: Result<()> = match &cli.command {
        Command::Simulate(args) => cli::simulate(args),
        Command::Import(args) => import::import(args),
        Command::Track(args) => cli::track(args),
        Command::Score(args) => cli::score(args),
        Command::Stats(args) => cli::stats(args),
        Command::Demo(args) => demo::demo(args),
        Command::Dev(args) => dev::run(args),
        // A failed regression check is exit code 1; bad input stays 2.
        Command::Bench(args) => match cli::bench(args) {
            Ok(true) => Ok(()),
            Ok(false) => return ExitCode::from(1),
            Err(e) => Err(e),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The work failed because an interrupt removed its folder: the handler exits.
        Err(_) if trellis_model::sequence::interrupted() => loop {
            std::thread::sleep(std::time::Duration::from_secs(1));
        },
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
