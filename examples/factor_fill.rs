//! The direct solve's factor size under both fill-reducing orders (issue 15, item 3): particles,
//! stored values of `L`, peak bytes and flops from the symbolic analysis alone, and its CPU time.
//! `cargo run --release --example factor_fill -- ASSEMBLY [a,b,c] [kt/kn]`

use lafield::estimate::cholesky::{FillOrdering, factor_size};
use lafield::io::assembly::{Assembly, ReadOptions};
use lafield::model::contact::{self, ContactLaw};
use lafield::model::network::Network;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = args
        .get(1)
        .ok_or_else(|| anyhow::anyhow!("usage: factor_fill ASSEMBLY [a,b,c] [kt/kn]"))?;
    let copies: Vec<usize> = args
        .get(2)
        .map_or("1,1,1", String::as_str)
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    let kt: f64 = args.get(3).map_or(Ok(1e-6), |s| s.parse())?;
    let (mut a, _) = Assembly::read_reporting(std::path::Path::new(dir), ReadOptions::default())?;
    if copies.iter().any(|&c| c != 1) {
        a = lafield::model::transform::replicate(&a, [copies[0], copies[1], copies[2]]);
    }
    let net = Network::from_assembly(&a);
    let elements = contact::elements(&net, &ContactLaw::with_ratio(kt));
    for ordering in [FillOrdering::Amd, FillOrdering::NestedDissection] {
        let start = std::time::Instant::now();
        let size = factor_size(net.len(), &elements, ordering)?;
        println!(
            "{ordering:?}\tparticles {}\tZ {:.3}\tL values {}\tpeak MiB {:.0}\tGFLOP {:.1}\tanalysis s {:.2}",
            size.particles,
            net.coordination(),
            size.entries,
            size.bytes as f64 / 1048576.0,
            size.flops / 1e9,
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
