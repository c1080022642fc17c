//! Prints the tensors of a checkpoint file as the encoders crate reads them (name, shape).
//! `cargo run -p encoders --example ckpt_keys -- FILE`

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: ckpt_keys FILE");
        std::process::exit(2);
    };
    match encoders::loader::read_checkpoint(std::path::Path::new(&path)) {
        Ok(map) => {
            for (k, t) in &map {
                println!("{k} {:?}", t.shape);
            }
            println!("{} tensors, {} values", map.len(), map.values().map(|t| t.data.len()).sum::<usize>());
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
