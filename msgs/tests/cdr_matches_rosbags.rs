//! The CDR bytes of every message equal those of an independent encoder: rosbags' serializer,
//! run from the project venv (the README's test command sets FURUTA_PYTHON).

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use furuta_msgs::samples;

fn python() -> String {
    std::env::var("FURUTA_PYTHON").unwrap_or_else(|_| {
        panic!("FURUTA_PYTHON is not set: run the README's test command (tests/run.sh), or point it at a Python with tests/python/requirements.txt installed")
    })
}

#[test]
fn cdr_bytes_equal_rosbags_serializer() {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/cdr_reference.py");
    let messages = samples::all();
    let mut input = String::new();
    for msg in &messages {
        input.push_str(&serde_json::json!({"type": msg.type_name(), "value": msg.to_json()}).to_string());
        input.push('\n');
    }
    let mut child = Command::new(python())
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cannot start the Python reference encoder");
    child.stdin.take().unwrap().write_all(input.as_bytes()).unwrap();
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "reference encoder failed:\n{}", String::from_utf8_lossy(&output.stderr));
    let lines: Vec<String> = String::from_utf8(output.stdout).unwrap().lines().map(str::to_string).collect();
    assert_eq!(lines.len(), messages.len());
    for (msg, reference_hex) in messages.iter().zip(&lines) {
        let ours: String = msg.to_cdr().unwrap().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(&ours, reference_hex, "CDR of {} differs from rosbags", msg.type_name());
    }
}
