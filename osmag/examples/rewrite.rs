//! Debug aid: parse a map and write it back (lossless round trip), to diff against the input.
//! `cargo run -p osmag --example rewrite -- IN.osm OUT.osm`
use osmag::{Map, MapOptions};
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let (Some(input), Some(output)) = (args.next(), args.next()) else {
        return Err("usage: rewrite IN.osm OUT.osm".into());
    };
    let m = Map::from_file(std::path::Path::new(&input), &MapOptions::default())?;
    m.write_atomic(std::path::Path::new(&output))?;
    Ok(())
}
