//! `host-sim`: the simulator CLI. Each subcommand's arguments and code live in the module it
//! belongs to (`sim`, `perception`, `learning`); this file only dispatches.

use clap::{Parser, Subcommand};
use host_sim::{campaign, learning, perception, sim};

/// The world around the virtual-fixture controller: run scenarios against the firmware over
/// CAN, detect connectors in images, learn trajectory fixtures from demonstrations.
#[derive(Debug, Parser)]
#[command(name = "host-sim", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scenario against the firmware over CAN and write a report.
    Run(sim::cli::RunArgs),
    /// Run a paired campaign: conditions × operator variants × seeds, resumable, sharded.
    Campaign(campaign::cli::CampaignArgs),
    /// Detect connectors in a grayscale image (seed 000 Alg. 1).
    Detect(perception::cli::DetectArgs),
    /// Render the in-hand camera image of the CubeSat scene from a TCP pose.
    Render(perception::cli::RenderArgs),
    /// Generate simulated CubeSat demonstrations (CSV, one file each).
    Demos(learning::cli::DemosArgs),
    /// Train a GMM on demonstrations (DTW + EM on R1xR3xS3, or EM on R^n).
    Train(learning::cli::TrainArgs),
    /// Turn a trained pose model into the firmware's GMR table (postcard bytes).
    Table(learning::cli::TableArgs),
    /// Plot demonstrations, GMM and GMR table like seed 000 Fig. 4 (SVG).
    Plot(learning::cli::PlotArgs),
    /// The library of virtual guides (seed 001): list, add, refine, revert, export.
    Guides(learning::cli::GuidesArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let r = match cli.command {
        Command::Run(a) => sim::cli::run(a),
        Command::Campaign(a) => campaign::cli::campaign(a),
        Command::Detect(a) => perception::cli::detect(a),
        Command::Render(a) => perception::cli::render_cmd(a),
        Command::Demos(a) => learning::cli::demos(a),
        Command::Train(a) => learning::cli::train(a),
        Command::Table(a) => learning::cli::table(a),
        Command::Plot(a) => learning::cli::plot(a),
        Command::Guides(a) => learning::cli::guides(a),
    };
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // The reader of stdout went away (`| head`): nothing is lost that anyone reads.
        Err(e) if host_sim::stdout::is_broken_pipe(&e) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("host-sim: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
