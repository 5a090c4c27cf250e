//! The fuzz crate's library: the input types of the structured targets (`inputs`), which the
//! targets decode with `arbitrary` and the seed generator (`gen_corpus.rs`) builds as typed
//! values, the writer of `arbitrary`'s byte format that turns those values into seed files
//! (`seed`), and helpers shared by the targets (`common`).

pub mod common;
pub mod inputs;
pub mod seed;
