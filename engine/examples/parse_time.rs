use std::time::Instant;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string(&args[1]).unwrap();
    let n = 20;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(
            servoscore_grammar::ScoreParser::parse(servoscore_grammar::Rule::file, &text).unwrap(),
        );
    }
    let pest = t.elapsed().as_secs_f64() / n as f64;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(servoscore::syntax::parse(&text));
    }
    let full = t.elapsed().as_secs_f64() / n as f64;
    let src = servoscore::SourceFile::new("x", text.clone());
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(servoscore::notes(&src));
    }
    let notes = t.elapsed().as_secs_f64() / n as f64;
    let t = Instant::now();
    for _ in 0..n {
        let mut o = servoscore_otamatone::Otamatone::nominal();
        std::hint::black_box(servoscore::compile(&src, &mut o, Default::default()));
    }
    let all = t.elapsed().as_secs_f64() / n as f64;
    println!(
        "pest {:.2} ms, parse+ast {:.2} ms, notes {:.2} ms, compile {:.2} ms",
        pest * 1e3,
        full * 1e3,
        notes * 1e3,
        all * 1e3
    );
}
use servoscore_grammar::Parser;
#[allow(dead_code)]
fn unused() {}
