//! A long never-panic run: the mutation suite's mutants (tests/mutation.rs)
//! for as long as asked, from a seed that changes every round, in process
//! under `catch_unwind` and, every 50th, through `l3d-hdr inspect` in a
//! child process (aborts, exit codes). Any mutant that panics or aborts is
//! kept in `tests/invalid/found-*` to become a regression file.
//!
//!     cargo run --release --example soak -- --minutes 10 [--seed N]

#[path = "../tests/common/mutate.rs"]
mod mutate;

use std::path::Path;
use std::time::{Duration, Instant};

const BUDGET_MIB: u64 = 64;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse::<f64>().ok())
    };
    let minutes = value("--minutes").unwrap_or(10.0);
    let first_seed = value("--seed").map(|v| v as u64).unwrap_or(1);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bin = root.join("target/release/l3d-hdr");
    let seeds = mutate::seeds();
    let dir = tempfile::tempdir().expect("a temporary folder");
    let keep_dir = root.join("tests/invalid");
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let t0 = Instant::now();
    let (mut total, mut ok, mut err, mut found) = (0u64, 0u64, 0u64, 0u64);
    let mut round = first_seed;
    while t0.elapsed() < Duration::from_secs_f64(minutes * 60.0) {
        let mut rng = mutate::rng(round);
        for i in 0..seeds.len() * 20 {
            let seed = &seeds[i % seeds.len()];
            let bytes = mutate::mutate(seed, &mut rng);
            let path = dir.path().join(format!("m.{}", seed.ext));
            std::fs::write(&path, &bytes).expect("write a mutant");
            let res = std::panic::catch_unwind(|| {
                if seed.ext == "toml" {
                    l3d_hdr::display::DisplayFile::read(&path)
                        .and_then(|f| f.resolve(&Default::default()))
                        .map(|_| ())
                } else {
                    l3d_hdr::pipeline::inspect(&path, BUDGET_MIB).map(|_| ())
                }
            });
            let mut bad = match res {
                Ok(Ok(())) => {
                    ok += 1;
                    None
                }
                Ok(Err(_)) => {
                    err += 1;
                    None
                }
                Err(_) => Some("panic"),
            };
            if bad.is_none() && i % 50 == 0 && bin.is_file() {
                let st = std::process::Command::new(&bin)
                    .arg("inspect")
                    .arg(&path)
                    .args(["--max-memory", &BUDGET_MIB.to_string()])
                    .output()
                    .expect("run l3d-hdr");
                if !matches!(st.status.code(), Some(c) if c < 100) {
                    bad = Some("abort");
                }
            }
            if let Some(kind) = bad {
                found += 1;
                let keep = keep_dir.join(format!(
                    "found-{kind}-{round}-{i}-{}.{}",
                    seed.name, seed.ext
                ));
                std::fs::write(&keep, &bytes).expect("keep the mutant");
                eprintln!(
                    "soak: {kind} on mutant {i} of {} (round {round}): kept {}",
                    seed.name,
                    keep.display()
                );
            }
            total += 1;
        }
        round += 1;
    }
    std::panic::set_hook(hook);
    println!(
        "soak: {total} mutants in {:.0} s over {} rounds from seed {first_seed}: {ok} read, {err} clear errors, {found} panics or aborts",
        t0.elapsed().as_secs_f64(),
        round - first_seed
    );
    if found > 0 {
        std::process::exit(1);
    }
}
