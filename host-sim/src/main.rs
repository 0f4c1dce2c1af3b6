//! `host-sim`: run the closed loop on the built-in scenario and report its accuracy.

use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};

use controller_core::Method;
use host_sim::hil;
use host_sim::report::{grid, grid_markdown, table};
use host_sim::scenario::Scenario;
use host_sim::session::LinkKind;
use host_sim::sim::run_with;

/// Closed-loop simulator for the RCM-constrained path-following controller.
#[derive(Debug, Parser)]
#[command(version, about, args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the closed loop once (the default when no command is given).
    Run(RunArgs),
    /// Host-in-the-loop: the same closed loop against the firmware binary, under QEMU
    /// (`--qemu`) or on a board (`--serial PORT`).
    Hil(HilArgs),
    /// Run both methods over Ts ∈ {0.1, 0.01, 0.001} s × v_tissue ∈ {1, 5, 10} mm/s and
    /// print the README's Markdown table.
    Table {
        /// Print the reports as a JSON array instead.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum MethodArg {
    /// The paper's laws with the errata fixed.
    Paper,
    /// Ours: exact pose increments (default).
    Precise,
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("target").required(true).args(["qemu", "serial"])))]
struct HilArgs {
    /// Run the emulated Cortex-M4F board (mps2-an386) under qemu-system-arm.
    #[arg(long)]
    qemu: bool,
    /// The firmware ELF to run under QEMU (default: build it with cargo).
    #[arg(long, value_name = "PATH", requires = "qemu")]
    elf: Option<std::path::PathBuf>,
    /// A board on this serial port, e.g. /dev/ttyACM0.
    #[arg(long, value_name = "PORT")]
    serial: Option<String>,
    /// Baud rate of the serial port.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    #[command(flatten)]
    scenario: ScenarioArgs,
}

/// What the paper scenario is run with, and how the result is printed (shared by `run`
/// and `hil`).
#[derive(Debug, Args)]
struct ScenarioArgs {
    /// Control laws.
    #[arg(long, value_enum, default_value = "precise")]
    method: MethodArg,
    /// Control period, s.
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    ts: Option<f32>,
    /// Tip speed along the tissue, m/s.
    #[arg(long, value_name = "M_PER_S", allow_negative_numbers = true)]
    v_tissue: Option<f32>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

impl ScenarioArgs {
    fn scenario(&self) -> Scenario {
        let method = match self.method {
            MethodArg::Paper => Method::Paper,
            MethodArg::Precise => Method::Precise,
        };
        Scenario::paper().with(Some(method), self.ts, self.v_tissue)
    }
}

fn run_hil(args: &HilArgs) -> Result<(), String> {
    let scenario = args.scenario.scenario();
    let report = if let Some(port) = &args.serial {
        hil::run_serial(&scenario, port, args.baud)
    } else {
        let elf = match &args.elf {
            Some(p) => p.clone(),
            None => hil::build_qemu_firmware("board-mps2-an386", &hil::workspace_root().join("target"))
                .map_err(|e| e.to_string())?,
        };
        hil::run_qemu(&scenario, &elf)
    }
    .map_err(|e| e.to_string())?;
    if args.scenario.json {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
    } else {
        print!("{}", table(&report.run));
        let d = &report.device;
        println!("  device: {:.0} round trips/s", d.round_trips_per_s);
        println!(
            "  step cost (Telemetry.step_cycles): approach mean {:.0} max {:.0}, insertion mean {:.0} max {:.0}",
            d.step_cycles_approach.mean,
            d.step_cycles_approach.max,
            d.step_cycles_insertion.mean,
            d.step_cycles_insertion.max
        );
        if let (Some(used), Some(size)) = (report.stack_used_bytes, report.stack_size_bytes) {
            println!("  stack: {used} of {size} bytes used");
        }
        if let Some(code) = report.exit_code {
            println!("  firmware exit status: {code}");
        }
    }
    if let Some(f) = &report.run.fault {
        return Err(format!("the run stopped on a fault: {f}"));
    }
    Ok(())
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum LinkArg {
    /// In-process controller, no firmware.
    Direct,
    /// The firmware over a virtual serial link (CRC-32 + COBS frames).
    Serial,
    /// The firmware over a virtual classic CAN bus.
    Can,
    /// The firmware over a virtual CAN FD bus.
    Canfd,
}

#[derive(Debug, Args)]
struct RunArgs {
    /// How the controller is reached.
    #[arg(long, value_enum, default_value = "direct")]
    link: LinkArg,
    #[command(flatten)]
    scenario: ScenarioArgs,
}

fn run_once(args: &RunArgs) -> Result<(), String> {
    let link = match args.link {
        LinkArg::Direct => LinkKind::Direct,
        LinkArg::Serial => LinkKind::Serial,
        LinkArg::Can => LinkKind::Can,
        LinkArg::Canfd => LinkKind::CanFd,
    };
    let report = run_with(&args.scenario.scenario(), link).map_err(|e| e.to_string())?;
    if args.scenario.json {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?);
    } else {
        print!("{}", table(&report));
    }
    if let Some(f) = &report.fault {
        return Err(format!("the run stopped on a fault: {f}"));
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        None => run_once(&cli.run),
        Some(Command::Run(args)) => run_once(args),
        Some(Command::Hil(args)) => run_hil(args),
        Some(Command::Table { json }) => grid().map_err(|e| e.to_string()).and_then(|rows| {
            if *json {
                println!("{}", serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?);
            } else {
                print!("{}", grid_markdown(&rows));
            }
            Ok(())
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
