//! Codec speed: encode + decode of a read/status pair (the state poll), both sides.
//!
//! `cargo bench -p actuator --bench codec`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use actuator::protocol::{Instruction, PacketFinder, encode_instruction, encode_status};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn pair(c: &mut Criterion) {
    let mut g = c.benchmark_group("codec");
    g.throughput(Throughput::Elements(1));
    let mut tx = Vec::with_capacity(64);
    let mut rx = Vec::with_capacity(64);
    let mut servo = PacketFinder::new();
    let mut host = PacketFinder::new();
    let data = [0x10u8, 0x00, 0x20, 0, 0, 0, 0x00, 0x08, 0, 0];
    g.bench_function("read_status_pair_encode_decode", |b| {
        b.iter(|| {
            tx.clear();
            encode_instruction(1, &Instruction::Read { addr: 126, len: 10 }, &mut tx).unwrap();
            servo.push(black_box(&tx));
            let p = servo.next_packet().unwrap().unwrap();
            let i = p.instruction().unwrap();
            black_box(i);
            rx.clear();
            encode_status(1, 0, &data, &mut rx).unwrap();
            host.push(black_box(&rx));
            let s = host.next_packet().unwrap().unwrap().status().unwrap();
            black_box(s.data[9]);
        });
    });
    g.finish();
}

criterion_group!(benches, pair);
criterion_main!(benches);
