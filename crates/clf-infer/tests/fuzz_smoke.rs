//! A bounded, seeded run of the bundle fuzz target (`crates/clf-infer/fuzz`, `cargo fuzz run
//! bundle` on nightly) on stable, so CI exercises it on every `make test`: the fixture
//! bundle's texts mutated with hostile numbers, cuts, duplicates and bit flips go through every
//! parser and check of the loader; then a few mutated manifests, re-sealed, go through the
//! whole `Cascade::load` (ONNX and golden cases included). Nothing may panic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use clf_infer::bundle::{__fuzz_bundle_texts, sha256_hex};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "1",
    "1e308",
    "-1e308",
    "1e999",
    "18446744073709551615",
    "4294967296",
    "0.0",
    "1.0",
    "null",
    "true",
    "\"x\"",
    "[]",
    "{}",
    "1000001",
    "263",
    "64",
];

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bundle")
}

fn mutate(rng: &mut Rng, input: &[u8]) -> Vec<u8> {
    let mut v = input.to_vec();
    for _ in 0..1 + rng.below(3) {
        if v.is_empty() {
            break;
        }
        match rng.below(4) {
            0 => {
                let i = rng.below(v.len());
                v[i] ^= 1 << rng.below(8);
            }
            1 => {
                // A hostile value after a random `:`.
                let colons: Vec<usize> = (0..v.len()).filter(|&i| v[i] == b':').collect();
                if let Some(&at) = colons.get(rng.below(colons.len())) {
                    let end = (at + 1..v.len())
                        .find(|&i| matches!(v[i], b',' | b'}' | b'\n'))
                        .unwrap_or(v.len());
                    let n = NUMBERS[rng.below(NUMBERS.len())];
                    v.splice(at + 1..end, format!(" {n}").bytes());
                }
            }
            2 => {
                let a = rng.below(v.len());
                let b = (a + 1 + rng.below(256)).min(v.len());
                v.drain(a..b);
            }
            _ => {
                let a = rng.below(v.len());
                let b = (a + 1 + rng.below(256)).min(v.len());
                let piece = v[a..b].to_vec();
                let at = rng.below(v.len());
                v.splice(at..at, piece);
            }
        }
    }
    v
}

#[test]
fn bundle_texts_fuzz_smoke() {
    let read = |f: &str| std::fs::read(fixture().join(f)).unwrap();
    let texts = [
        read("bundle.json"),
        read("gb.json"),
        read("golden.json"),
        read("SHA256SUMS"),
    ];
    assert_eq!(
        __fuzz_bundle_texts(&texts[0], &texts[1], &texts[2], &texts[3]),
        4
    );
    let mut rng = Rng(0xB0_4D1E_5EED);
    let mut parsed = 0;
    let iterations = 400;
    for _ in 0..iterations {
        let mut t = texts.clone();
        let k = rng.below(4);
        t[k] = mutate(&mut rng, &t[k]);
        parsed += __fuzz_bundle_texts(&t[0], &t[1], &t[2], &t[3]);
    }
    assert!(
        parsed > iterations * 2,
        "mutations left too little parseable: {parsed}"
    );
}

fn seal(dir: &Path) {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "SHA256SUMS")
        .collect();
    names.sort();
    let text: String = names
        .iter()
        .map(|n| {
            format!(
                "{}  {n}\n",
                sha256_hex(&std::fs::read(dir.join(n)).unwrap())
            )
        })
        .collect();
    std::fs::write(dir.join("SHA256SUMS"), text).unwrap();
}

#[test]
fn whole_loader_fuzz_smoke() {
    let mut rng = Rng(0x10AD_5EED);
    let manifest = std::fs::read(fixture().join("bundle.json")).unwrap();
    let mut refused = 0;
    for _ in 0..8 {
        let d = tempfile::tempdir().unwrap();
        for e in std::fs::read_dir(fixture()).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), d.path().join(e.file_name())).unwrap();
        }
        std::fs::write(d.path().join("bundle.json"), mutate(&mut rng, &manifest)).unwrap();
        seal(d.path());
        refused += usize::from(
            clf_infer::Cascade::load(d.path(), clf_infer::CascadeConfig::default()).is_err(),
        );
    }
    assert!(refused > 0, "no mutation was refused");
}
