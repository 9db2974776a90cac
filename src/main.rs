//! The `vservo` command line ([`vservo::cli`]).

fn main() {
    if let Err(e) = vservo::cli::run_cli() {
        // One line: the chain of contexts joined.
        let msg = format!("{e:#}").replace('\n', " ");
        eprintln!("error: {msg}");
        std::process::exit(1);
    }
}
