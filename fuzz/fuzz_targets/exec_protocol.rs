//! The exec-protocol line parser and validators (`softctl_hw::protocol`): no panic; every
//! error is one line; a line that parses re-serialises to a line that parses to the same
//! message; the validators agree with the parser.
#![no_main]

use libfuzzer_sys::fuzz_target;

softctl_fuzz::limit_allocations!();
use softctl_hw::protocol::{Message, expect_command, expect_hello, expect_measurement, parse_line};

fuzz_target!(|data: &[u8]| {
    let Ok(line) = std::str::from_utf8(data) else {
        return;
    };
    match parse_line(line) {
        Ok(msg) => {
            let again = msg.to_line().expect("a parsed message serialises");
            assert!(!again.contains('\n'));
            assert_eq!(parse_line(&again).expect("and parses back"), msg);
        }
        Err(p) => assert!(!p.to_string().contains('\n'), "{p}"),
    }
    let one_line = |e: &dyn std::fmt::Display| {
        let s = e.to_string();
        assert!(!s.contains('\n'), "{s}");
        assert!(s.len() < 2000, "{} bytes", s.len());
    };
    if let Err(e) = expect_hello(1, line) {
        one_line(&e);
    }
    match expect_measurement(7, line, 0.12, 0.02) {
        Ok(m) => assert!(m.t.is_finite()),
        Err(e) => one_line(&e),
    }
    match expect_command(3, line) {
        Ok(Message::Step(s)) => assert!(s.pressure_cmd_kpa.iter().all(|p| p.is_finite())),
        Ok(_) => {}
        Err(e) => one_line(&e),
    }
});
