//! Any bytes as a candump line: the parser and the human decoder return,
//! never panic.
#![no_main]
use can_proto::{log, pretty};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|input: &[u8]| {
    let text = String::from_utf8_lossy(input);
    for line in text.split('\n') {
        let _ = log::parse_line(line);
    }
    let mut d = pretty::Decoder::new();
    for (n, line) in text.split('\n').enumerate() {
        if let Ok(Some(rec)) = d.feed(n as u64, line) {
            let _ = pretty::format_record(&rec);
        }
    }
});
