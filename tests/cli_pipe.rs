//! Output into a closed pipe (`hoi-gpu ... | head`) must end the program quietly, not panic.

use std::io::Read;
use std::process::{Command, Stdio};

#[test]
fn printing_into_a_closed_pipe_does_not_panic() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_hoi-gpu"))
        .arg("skeleton")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("hoi-gpu starts");
    drop(child.stdout.take()); // the reader goes away before anything is printed
    let mut stderr = String::new();
    child.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    child.wait().unwrap();
    assert!(!stderr.contains("panicked"), "hoi-gpu panicked on a closed pipe:\n{stderr}");
}
