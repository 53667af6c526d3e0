//! Project tasks: `cargo xtask fmu` builds and packages the FMUs (the controller and the floater
//! plant) and the SSP of their closed loop, `cargo xtask check-generated` fails when a
//! checked-in generated file (modelDescription XML, C header, SystemStructure.ssd, the plant's
//! variable table in fmu/README.md) is stale.

mod docs;
mod generate;
mod package;
mod ssp;
mod tables;

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("fmu") => package::fmu(),
        Some("generate") => generate::write_all().map(|_| ()),
        Some("check-generated") => generate::check_all(),
        _ => {
            eprintln!(
                "usage: cargo xtask <task>\n\n\
                 fmu              build the cdylibs (release), regenerate the generated files, write\n\
                 \x20                <target dir>/fmu/UvmsZmpController.fmu, UvmsFloaterPlant.fmu and the\n\
                 \x20                closed loop's SSP UvmsZmp.ssp (target/, or $CARGO_TARGET_DIR)\n\
                 generate         regenerate modelDescription/<FMU>.xml and fmu/include/<FMU>.h of both FMUs,\n\
                 \x20                modelDescription/SystemStructure.ssd and the plant's table in fmu/README.md\n\
                 check-generated  fail if those checked-in files differ from what the code generates"
            );
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("xtask: {e}");
            ExitCode::FAILURE
        }
    }
}
