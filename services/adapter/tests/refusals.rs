//! Refused goals through `handle_adapt` (in one process, no IPC): the reply carries each goal's
//! reason, the store's record keeps it as its typed field (the note says only why), and a
//! repeated request replies from that field, whatever the note says.

use std::path::{Path, PathBuf};

use gdgr_adapt::{AdaptConfig, Adapter};
use gdgr_adapter::handle_adapt;
use gdgr_core::{Cell, DecisionKind, RefusalReason};
use gdgr_msg::{GrTask, GrTaskOptions};
use gdgr_store::Store;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn refusal_reasons_are_stored_as_fields_and_replied_from_them() {
    let dir = tempfile::Builder::new()
        .prefix("gdgr-adapter-refusals-")
        .tempdir()
        .unwrap();
    let state = dir.path();
    let store = Store::open(state).unwrap();
    let mut adapter = gdgr_adapter::Domains::new(
        Adapter::domain_adaptation(
            &store,
            &root().join("policies/four_rooms"),
            AdaptConfig::default(),
        )
        .unwrap(),
    );
    let wall = adapter.primary().maze.cell_center(Cell::new(5, 0));
    let outside = [7.5, 0.0];
    let task = GrTask::new(
        7,
        adapter.primary.0,
        &[wall, outside],
        GrTaskOptions::default(),
    )
    .unwrap();
    let want = [RefusalReason::InWall, RefusalReason::OutOfBounds];

    let reply = handle_adapt(&store, &mut adapter, state, &task).unwrap();
    for (d, r) in reply.decisions().iter().zip(want) {
        assert_eq!(d.kind(), Ok(DecisionKind::Refused));
        assert_eq!(d.refusal(), Ok(Some(r)));
    }

    let mut a = store.adapted(7).unwrap().unwrap();
    for (d, r) in a.task.decisions.iter().zip(want) {
        assert_eq!((d.kind, d.refusal), (DecisionKind::Refused, Some(r)));
        assert!(!d.note.starts_with('['), "no tag in the note: {}", d.note);
    }
    assert!(a.task.decisions[0].note.contains("inside a wall"));

    // the repeat is answered from the typed field: a note that looks like another tag is text
    a.task.decisions[0].note = "[OutOfBounds] edited by hand".into();
    store.put_adapted(&a).unwrap();
    let again = handle_adapt(&store, &mut adapter, state, &task).unwrap();
    assert_eq!(again, reply);
    assert_eq!(
        again.decisions()[0].refusal(),
        Ok(Some(RefusalReason::InWall))
    );
}
