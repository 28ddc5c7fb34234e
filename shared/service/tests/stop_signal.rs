//! SIGTERM stays requested: iceoryx2 forgets a signal once read, the runtime must not.
//! (Its own test binary: the stop flag is process-wide.)

use gdgr_msg::ProcessKind;
use gdgr_service::Runtime;

#[test]
fn sigterm_is_sticky_and_does_not_kill_the_process() {
    let prefix = format!("svc-stop-{}", std::process::id());
    let rt = Runtime::start_with(ProcessKind::Test, &prefix, 0).unwrap();
    assert!(!rt.stop_requested());
    assert!(!gdgr_service::stop_signalled());
    // SAFETY: raising a signal at ourselves; the runtime installed handlers for it.
    assert_eq!(unsafe { libc::raise(libc::SIGTERM) }, 0);
    // iceoryx2's own handler saw it too (ours chains to it, it was not replaced)...
    assert!(rt.node().wait(std::time::Duration::ZERO).is_err());
    // ...and having been read there once, the runtime still reports it.
    assert!(rt.stop_requested());
    assert!(
        rt.stop_requested(),
        "the second check must still see the stop"
    );
    assert!(gdgr_service::stop_signalled());
}
