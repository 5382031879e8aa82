//! Compiles proto/torqueloop.proto — the one definition of the recording's messages — into
//! Rust types (`$OUT_DIR/torqueloop.rs`) and into the FileDescriptorSet the recording's schema
//! records carry (`$OUT_DIR/torqueloop.fds`), with protox, so no `protoc` is needed.

use prost::Message;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/torqueloop.proto");
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    let with_comments = protox::Compiler::new(["proto"])?
        .include_source_info(true)
        .open_file("torqueloop.proto")?
        .file_descriptor_set();
    // What a file carries: the descriptors without the comments (a reader needs no more).
    let mut bare = with_comments.clone();
    for file in &mut bare.file {
        file.source_code_info = None;
    }
    std::fs::write(out.join("torqueloop.fds"), bare.encode_to_vec())?;
    prost_build::Config::new().compile_fds(with_comments)?;
    Ok(())
}
