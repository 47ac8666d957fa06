//! epwd's log on stderr whose reader went away (a journal stream restarted,
//! a terminal closed): a log line that cannot be written is dropped and the
//! daemon goes on. (tracing-subscriber's default reports the failed write
//! with `eprintln!`, which panics when stderr is the broken pipe.)
//! Its own test binary without the harness: it replaces this process's
//! stderr, and the harness would capture `eprintln!` away from it.

fn main() {
    let mut fds = [0i32; 2];
    // SAFETY: pipe fills the two descriptors; dup2 puts the write end on
    // stderr; the read end is closed, so every write to stderr is EPIPE
    // (SIGPIPE is ignored by the Rust runtime).
    unsafe {
        assert_eq!(libc::pipe(fds.as_mut_ptr()), 0);
        assert!(libc::dup2(fds[1], 2) >= 0);
        libc::close(fds[0]);
        libc::close(fds[1]);
    }
    epwd::service::init_logging("stderr");
    let r = std::panic::catch_unwind(|| {
        for n in 0..10 {
            tracing::warn!(n, "a line nobody reads");
        }
    });
    if r.is_err() {
        // stderr is gone: say it on stdout.
        println!("FAILED: a log line to a broken stderr pipe panicked");
        std::process::exit(1);
    }
    println!("test logging_to_a_broken_stderr_pipe_does_not_panic ... ok");
}
