//! Value parsers shared by several commands' flags.

/// A `--threads` value: 0 means every core; more than the machine has is
/// capped at its core count with a warning, since extra workers only contend
/// (and LibTorch's spinning OpenMP threads make it minutes, not seconds).
pub fn threads(s: &str) -> Result<usize, String> {
    let n: usize = s
        .parse()
        .map_err(|_| format!("expected a whole number of threads, got {s:?}"))?;
    let cores = std::thread::available_parallelism()
        .map(|c| c.get())
        .unwrap_or(1);
    if n > cores {
        eprintln!(
            "warning: --threads {n} is more than this machine's {cores} cores; using {cores}"
        );
        return Ok(cores);
    }
    Ok(n)
}
