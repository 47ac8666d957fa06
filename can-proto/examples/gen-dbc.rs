//! Prints the DBC generated from the message tables:
//! `cargo run -p can-proto --example gen-dbc > can-proto/epw.dbc`.
fn main() {
    print!("{}", can_proto::dbc::generate());
}
