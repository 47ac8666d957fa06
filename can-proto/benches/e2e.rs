//! The E2E protection's cost: the CRC of an 8-byte MotorFeedback frame with
//! the `crc` crate (what the codecs use) beside the table the project once
//! wrote by hand, and a whole encode and decode.
//! `cargo bench -p can-proto --bench e2e`; quote medians of several runs.

use can_proto::{DriveFlags, MotorFeedback, Side};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

const fn table() -> [u8; 256] {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u8;
        let mut b = 0;
        while b < 8 {
            c = if c & 0x80 != 0 { (c << 1) ^ 0x1D } else { c << 1 };
            b += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}
static TABLE: [u8; 256] = table();

/// The hand-written table with Profile 1's parameters (start 0x00, no
/// final XOR; it ran J1850's 0xFF/0xFF until issue 25).
fn by_hand(id: u16, data: &[u8]) -> u8 {
    let mut s = 0x00u8;
    for &b in id.to_le_bytes().iter().chain(&data[1..]) {
        s = TABLE[(s ^ b) as usize];
    }
    s
}

fn benches(c: &mut Criterion) {
    let f =
        MotorFeedback { side: Side::R, counter: 7, position_counts: 0xDEAD_BEEF, current_a: -4.321, flags: DriveFlags::default() }.encode();
    assert_eq!(by_hand(0x0E03, &f.data), can_proto::e2e::crc_of(0x0E03, &f.data));
    c.bench_function("crc_of, crc crate, 8-byte frame", |b| b.iter(|| can_proto::e2e::crc_of(black_box(0x0E03), black_box(&f.data))));
    c.bench_function("crc, the old hand-written table", |b| b.iter(|| by_hand(black_box(0x0E03), black_box(&f.data))));
    c.bench_function("MotorFeedback encode + decode", |b| {
        b.iter(|| {
            let m = MotorFeedback {
                side: Side::R,
                counter: 7,
                position_counts: black_box(12345),
                current_a: 1.0,
                flags: DriveFlags::default(),
            };
            MotorFeedback::decode(&m.encode()).unwrap()
        })
    });
}

criterion_group!(e2e, benches);
criterion_main!(e2e);
