//! `cargo run --example check -- FILE...`: prints what the validator says.
fn main() {
    for a in std::env::args().skip(1) {
        match rigcal_pipeline::load(a.as_ref()) {
            Ok(p) => println!("{a}: ok, start order {:?}", p.start_order()),
            Err(e) => println!("{e}"),
        }
    }
}
