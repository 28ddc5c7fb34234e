//! The store's record decoders, through `gdgr_store::fuzz_decode` (the store's own tests mutate
//! valid records; here the first input byte picks the tree or file, the rest is its bytes).

use std::hint::black_box;

use super::Target;
use crate::harness;
use crate::mutate::InputKind;

pub fn targets() -> Vec<Target> {
    vec![Target {
        name: "store-records",
        about: "every record kind of the information-state store and its ledger and observer \
                files (gdgr_store::fuzz_decode; the first byte picks the tree)",
        kind: InputKind::Binary,
        seeds: || {
            // One seed per tree: its index, a format byte, a few zeros (postcard's smallest
            // values), so that mutations start from each decoder.
            Ok((0..gdgr_store::fuzz_targets().len())
                .flat_map(|i| {
                    let i = i as u8;
                    [vec![i, 1, 0, 0, 0, 0, 0, 0, 0], vec![i, 2, 0, 0], vec![i]]
                })
                .collect())
        },
        harness: harness!(|input: &[u8]| {
            let trees = gdgr_store::fuzz_targets();
            if let Some((&pick, bytes)) = input.split_first() {
                let tree = trees[usize::from(pick) % trees.len()];
                let _ = black_box(gdgr_store::fuzz_decode(tree, bytes));
            }
        }),
    }]
}
