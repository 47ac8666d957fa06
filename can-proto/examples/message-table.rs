//! Prints the message table and layouts for docs/can-protocol.md:
//! `cargo run -p can-proto --example message-table`.
fn main() {
    print!("{}", can_proto::dbc::markdown_messages());
}
