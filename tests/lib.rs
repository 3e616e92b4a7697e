//! Integration tests of wriggler: the registry, every pipeline file, invalid-pipeline fixtures, and runs
//! through the lake read back by independent readers (the `mcap` crate, polars, the `parquet` crate).
