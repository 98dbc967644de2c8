// temporary analysis tool (not committed)
use copilot_runfile::recorder::{read_all, Recorder};
fn main() {
    let p = std::env::args().nth(1).unwrap();
    let out = std::path::PathBuf::from(std::env::args().nth(2).unwrap());
    let f = read_all(std::path::Path::new(&p)).unwrap();
    let mut rec = Recorder::create(&out, f.header.clone()).unwrap();
    for r in &f.steps {
        rec.step(*r).unwrap();
    }
    for e in &f.events {
        rec.event(e.clone()).unwrap();
    }
    let out = rec.finish(f.summary.unwrap()).unwrap();
    let g = read_all(&out).unwrap();
    assert_eq!(g.steps, f.steps);
    assert_eq!(g.damaged, None);
    let n = std::fs::metadata(&out).unwrap().len();
    let m = std::fs::metadata(&p).unwrap().len();
    println!(
        "in {m} B ({:.1}/step) -> out {n} B ({:.1}/step), {} steps",
        m as f64 / f.steps.len() as f64,
        n as f64 / f.steps.len() as f64,
        f.steps.len()
    );
}
