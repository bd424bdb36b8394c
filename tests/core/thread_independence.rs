//! One horde gives bit-identical predictions and weights on 1 and on 2 threads:
//! every block's arithmetic is fixed, so scheduling cannot change a number.

use horde::Horde;
use horde::horde::{PlainDemon, TraceMethod};
use horde::workload::{self, Sensors};

fn run(threads: usize, method: TraceMethod) -> (Vec<u64>, Vec<u64>) {
    let specs = workload::demons(2_400, 3);
    let features = workload::tile_coder();
    let n = horde::features::FeatureMap::len(&features);
    let mut b = Horde::builder(features)
        .threads(threads)
        .trace_method(method)
        .block_demons(64);
    for s in &specs {
        b.add(s.clone()).unwrap();
    }
    // User-written demons run in the same parallel step.
    for s in specs.iter().take(3) {
        b.add_custom(Box::new(PlainDemon::new(s.clone(), n).unwrap()));
    }
    let mut h = b.build().unwrap();
    let mut sensors = Sensors::new(5);
    h.start(sensors.values()).unwrap();
    for t in 0..300 {
        h.step(sensors.step(), t % 97 == 96).unwrap();
    }
    let predictions = h.predictions().iter().map(|v| v.to_bits()).collect();
    let weights = (0..specs.len())
        .step_by(7)
        .flat_map(|i| h.weights(h.id(i).unwrap()).unwrap())
        .map(f64::to_bits)
        .collect();
    (predictions, weights)
}

#[test]
fn deferred_traces_are_bit_identical_on_one_and_two_threads() {
    let one = run(1, TraceMethod::default());
    let two = run(2, TraceMethod::default());
    assert!(one.0 == two.0, "predictions differ between 1 and 2 threads");
    assert!(one.1 == two.1, "weights differ between 1 and 2 threads");
}

#[test]
fn direct_traces_are_bit_identical_on_one_and_two_threads() {
    let method = TraceMethod::Direct { threshold: 0.0 };
    assert!(run(1, method) == run(2, method));
}
