//! Replays every input of the committed fuzz corpus (`tests/fuzz/corpus/<target>/`) through its
//! target, so what the fuzzers found once stays fixed without the fuzzer in CI.

use std::path::Path;

use imaginarium_tests::fuzz::TARGETS;

#[test]
fn every_corpus_input_runs_clean() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    for (name, target) in TARGETS {
        let dir = corpus.join(name);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .flatten()
            .map(|e| e.path())
            .collect();
        inputs.sort();
        assert!(!inputs.is_empty(), "no corpus for {name}");
        for input in inputs {
            let bytes = std::fs::read(&input).unwrap();
            let run = std::panic::catch_unwind(|| target(&bytes));
            assert!(run.is_ok(), "{name} panicked on {}", input.display());
        }
    }
}

/// Mutation fuzzing without the fuzzer: every target runs on random mutations of its corpus for a
/// bounded time (`IMAGINARIUM_FUZZ_SECS` per target, 5 s in CI), seeded so a failure reproduces
/// (`IMAGINARIUM_FUZZ_SEED`). Coverage-guided fuzzing is `cargo fuzz` in `tests/fuzz`.
#[test]
fn mutated_corpus_inputs_never_panic() {
    use rand::{Rng, SeedableRng};
    let secs: f64 = std::env::var("IMAGINARIUM_FUZZ_SECS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5.0);
    let seed: u64 = std::env::var("IMAGINARIUM_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for (name, target) in TARGETS {
        let seeds: Vec<Vec<u8>> = std::fs::read_dir(corpus.join(name))
            .unwrap()
            .flatten()
            .map(|e| std::fs::read(e.path()).unwrap())
            .collect();
        let start = std::time::Instant::now();
        let mut runs = 0u64;
        while start.elapsed().as_secs_f64() < secs {
            let mut input = seeds[rng.random_range(0..seeds.len())].clone();
            for _ in 0..rng.random_range(1..6) {
                mutate(&mut input, &seeds, &mut rng);
            }
            let run = std::panic::catch_unwind(|| target(&input));
            assert!(run.is_ok(), "{name} panicked on {:?}", String::from_utf8_lossy(&input));
            runs += 1;
        }
        println!("fuzz {name}: {runs} executions in {secs} s (seed {seed})");
    }
}

/// One mutation: flip, insert, delete or duplicate bytes, splice in part of another seed, or
/// replace a number-looking run with an extreme value.
fn mutate(input: &mut Vec<u8>, seeds: &[Vec<u8>], rng: &mut impl rand::Rng) {
    let at = |rng: &mut dyn rand::RngCore, len: usize| if len == 0 { 0 } else { (rng.next_u64() as usize) % len };
    match rng.random_range(0..7) {
        0 if !input.is_empty() => {
            let i = at(rng, input.len());
            input[i] ^= 1 << rng.random_range(0..8);
        }
        1 => {
            let i = at(rng, input.len() + 1);
            input.insert(i.min(input.len()), rng.random());
        }
        2 if !input.is_empty() => {
            let i = at(rng, input.len());
            let n = rng.random_range(1..=16).min(input.len() - i);
            input.drain(i..i + n);
        }
        3 if !input.is_empty() => {
            let i = at(rng, input.len());
            let n = rng.random_range(1..=32).min(input.len() - i);
            let chunk = input[i..i + n].to_vec();
            input.splice(i..i, chunk);
        }
        4 => {
            let other = &seeds[at(rng, seeds.len())];
            if !other.is_empty() {
                let i = at(rng, other.len());
                let n = rng.random_range(1..=64).min(other.len() - i);
                let j = at(rng, input.len() + 1).min(input.len());
                input.splice(j..j, other[i..i + n].iter().copied());
            }
        }
        5 => {
            const EXTREMES: [&[u8]; 8] = [
                b"0",
                b"-1",
                b"4294967297",
                b"1e309",
                b"NaN",
                b"\"\"",
                b"null",
                b"99999999999999999999",
            ];
            if let Some(i) = input.iter().position(|b| b.is_ascii_digit()) {
                let end = input[i..]
                    .iter()
                    .position(|b| !b.is_ascii_digit())
                    .map_or(input.len(), |e| i + e);
                input.splice(i..end, EXTREMES[at(rng, EXTREMES.len())].iter().copied());
            }
        }
        _ => input.truncate(at(rng, input.len() + 1)),
    }
}
