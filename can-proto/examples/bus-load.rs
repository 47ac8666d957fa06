//! Prints the bus-load table of the default schedule (1 kHz control) at
//! 1 Mbit/s: `cargo run -p can-proto --example bus-load [RATE_HZ]`.
fn main() {
    let rate = std::env::args().nth(1).and_then(|a| a.parse::<f64>().ok()).unwrap_or(1000.0);
    print!("{}", can_proto::busload::markdown_table(rate));
}
