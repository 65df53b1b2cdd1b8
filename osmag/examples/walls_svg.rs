//! Debug aid: draws one level's walls (exterior red, interior black) and doors (green) as SVG.
//! `cargo run -p osmag --example walls_svg -- MAP.osm LEVEL > out.svg`
use osmag::{Map, MapOptions};
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args.next().ok_or("usage: walls_svg MAP.osm LEVEL")?;
    let level: i32 = args
        .next()
        .ok_or("usage: walls_svg MAP.osm LEVEL")?
        .parse()?;
    let m = Map::from_file(std::path::Path::new(&path), &MapOptions::default())?;
    let (lo, hi) = m.bounds(level).ok_or("no such level")?;
    let s = 8.0;
    let (w, h) = ((hi[0] - lo[0]) * s + 20.0, (hi[1] - lo[1]) * s + 20.0);
    let px = |p: [f64; 2]| (10.0 + (p[0] - lo[0]) * s, 10.0 + (hi[1] - p[1]) * s);
    println!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{w:.0}' height='{h:.0}'><rect width='100%' height='100%' fill='white'/>"
    );
    for wall in m.walls_on(level) {
        let (a, b) = (px(wall.a), px(wall.b));
        let c = if wall.exterior { "red" } else { "black" };
        println!(
            "<line x1='{:.1}' y1='{:.1}' x2='{:.1}' y2='{:.1}' stroke='{c}' stroke-width='1.5'/>",
            a.0, a.1, b.0, b.1
        );
    }
    for p in m.passages().iter().filter(|p| p.level == level) {
        let (a, b) = (px(p.a), px(p.b));
        println!(
            "<line x1='{:.1}' y1='{:.1}' x2='{:.1}' y2='{:.1}' stroke='lime' stroke-width='4' opacity='0.6'/>",
            a.0, a.1, b.0, b.1
        );
    }
    println!("</svg>");
    Ok(())
}
