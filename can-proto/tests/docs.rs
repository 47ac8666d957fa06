//! The generated tables in `docs/can-protocol.md` and `can-proto/README.md`
//! are the ones the code produces now.

fn generated_section(path: &str) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let start = text.find("<!-- generated:").unwrap_or_else(|| panic!("{path}: no generated section"));
    let body = &text[start..];
    let body = &body[body.find('\n').unwrap() + 1..];
    let end = body.find("<!-- end generated -->").unwrap();
    body[..end].to_string()
}

#[test]
fn protocol_doc_table_is_current() {
    let doc = generated_section(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/can-protocol.md"));
    assert!(
        doc == can_proto::dbc::markdown_messages(),
        "docs/can-protocol.md is stale: regenerate with `cargo run -p can-proto --example message-table`"
    );
}

#[test]
fn readme_bus_load_table_is_current() {
    let doc = generated_section(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"));
    assert!(
        doc == can_proto::busload::markdown_table(1000.0),
        "can-proto/README.md is stale: regenerate with `cargo run -p can-proto --example bus-load`"
    );
}
