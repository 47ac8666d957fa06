//! Writes the emulated CiA 402 drive's EDS to stdout:
//! `cargo run -p epw-plant --example gen-eds > plant-emulator/eds/epw-drive.eds`.
fn main() {
    print!("{}", epw_plant::cia402::eds::eds());
}
