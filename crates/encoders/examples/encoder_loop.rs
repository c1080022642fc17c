//! Runs one `paper` encoder forward in a loop at batch 1 on random inputs, for a profiler
//! (`perf record -g target/release/examples/encoder_loop mae 20`); prints frames/s.
//! `cargo build --release -p encoders --example encoder_loop`

use std::time::Instant;

use burn::tensor::{Device, Distribution, Tensor};

fn main() {
    let mut args = std::env::args().skip(1);
    let which = args.next().unwrap_or_else(|| "mae".into());
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(10);
    let dev = Device::flex();
    let run = |f: &dyn Fn()| {
        f();
        let t0 = Instant::now();
        for _ in 0..n {
            f();
        }
        println!("{which}: {:.2} per s over {n} runs", n as f64 / t0.elapsed().as_secs_f64());
    };
    let image = |px: usize| Tensor::<4>::random([1, 3, px, px], Distribution::Normal(0.0, 1.0), &dev);
    match which.as_str() {
        "mae" => {
            let cfg = encoders::mae::MaeConfig::paper();
            let img = image(cfg.image_size);
            let m = cfg.init(1, &dev).expect("paper MAE");
            run(&|| {
                let _ = m.forward(img.clone()).into_data();
            });
        }
        "dino" => {
            let cfg = encoders::dinov2::Dinov2Config::paper();
            let img = image(cfg.input_size);
            let m = cfg.init(2, &dev).expect("paper DINOv2");
            run(&|| {
                let _ = m.forward(img.clone()).into_data();
            });
        }
        "text" => {
            let m = encoders::ClipTextConfig::paper().init(3, &dev).expect("paper CLIP text");
            let mut ids: Vec<u32> = (0..16u32).map(|i| 320 + 37 * i).collect();
            ids[0] = 49406;
            ids[15] = 49407;
            let rows = vec![ids];
            run(&|| {
                let _ = m.forward(&rows, &dev).expect("forward").pooled.into_data();
            });
        }
        other => {
            eprintln!("unknown encoder `{other}` (mae, dino, text)");
            std::process::exit(2);
        }
    }
}
