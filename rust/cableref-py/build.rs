//! Compiles `csrc/jpeg_region.c` against the system's libjpeg-turbo when there is one (found by
//! pkg-config as `libjpeg`) and sets `cfg(jpeg_region)`. Without it the module builds all the
//! same and `cableref._core.JPEG_REGION_DECODE` is False: frames are then decoded whole, by
//! OpenCV. `CABLEREF_NO_LIBJPEG=1` builds without it on purpose.

fn main() {
    println!("cargo::rustc-check-cfg=cfg(jpeg_region)");
    println!("cargo::rerun-if-changed=csrc/jpeg_region.c");
    println!("cargo::rerun-if-env-changed=CABLEREF_NO_LIBJPEG");
    if std::env::var_os("CABLEREF_NO_LIBJPEG").is_some_and(|v| !v.is_empty() && v != "0") {
        println!("cargo::warning=CABLEREF_NO_LIBJPEG is set: frames are decoded whole");
        return;
    }
    let lib = match pkg_config::Config::new()
        .atleast_version("1.5")
        .cargo_metadata(false)
        .probe("libjpeg")
    {
        Ok(lib) => lib,
        Err(e) => {
            println!("cargo::warning=no libjpeg-turbo found ({e}); frames are decoded whole");
            return;
        }
    };
    let mut build = cc::Build::new();
    build.file("csrc/jpeg_region.c").warnings(true).opt_level(2);
    for dir in &lib.include_paths {
        build.include(dir);
    }
    if let Err(e) = build.try_compile("cableref_jpeg_region") {
        println!(
            "cargo::warning=libjpeg without partial decompression ({e}); frames are decoded whole"
        );
        return;
    }
    for dir in &lib.link_paths {
        println!("cargo::rustc-link-search=native={}", dir.display());
    }
    for name in &lib.libs {
        println!("cargo::rustc-link-lib={name}");
    }
    println!("cargo::rustc-cfg=jpeg_region");
}
