//! Embeds an rpath to libtorch's library folder, so the `wriggler` binary runs without LD_LIBRARY_PATH.

fn main() {
    // torch-sys declares `links = "tch"` and exports its library folder to direct dependents.
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    match std::env::var("DEP_TCH_LIBTORCH_LIB") {
        Ok(lib) => {
            // Resolve the repository's `.wriggler/libtorch` link so the binary keeps working if moved.
            let lib = std::fs::canonicalize(&lib)
                .map(|p| p.display().to_string())
                .unwrap_or(lib);
            println!("cargo:rustc-link-arg=-Wl,-rpath,{lib}");
            println!("cargo:rustc-env=WRIGGLER_LIBTORCH_LIB={lib}");
        }
        Err(_) => println!("cargo:rustc-env=WRIGGLER_LIBTORCH_LIB=unknown"),
    }
}
