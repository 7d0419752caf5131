//! Fuzzes the bridge protocol decoder (`usdstereo::bridge::protocol::decode`)
//! with arbitrary bytes. Invariants: it never panics and never allocates
//! more than the bytes that arrived justify (libFuzzer's -rss_limit_mb and
//! -malloc_limit_mb catch that); a frame it accepts re-encodes to a frame
//! that decodes to the same message; every typed blob access on it is either
//! an error or consistent with the blob's length.
#![no_main]

use libfuzzer_sys::fuzz_target;
use serde_json::Value;
use usdstereo::bridge::protocol::{decode, write_message, Message};

fn blob_refs<'a>(v: &'a Value, out: &mut Vec<&'a Value>) {
    match v {
        Value::Object(m) => {
            if m.contains_key("blob") {
                out.push(v);
            }
            for x in m.values() {
                blob_refs(x, out);
            }
        }
        Value::Array(a) => a.iter().for_each(|x| blob_refs(x, out)),
        _ => {}
    }
}

fn check(msg: &Message) {
    let mut refs = Vec::new();
    blob_refs(&msg.header, &mut refs);
    for r in refs {
        if let Ok((v, shape)) = msg.f64s(r) {
            assert_eq!(v.len(), shape.iter().product::<usize>());
        }
        if let Ok((v, shape)) = msg.f32s(r) {
            assert_eq!(v.len(), shape.iter().product::<usize>());
        }
        if let Ok((v, shape)) = msg.i32s(r) {
            assert_eq!(v.len(), shape.iter().product::<usize>());
        }
        if let Ok((v, shape)) = msg.u32s(r) {
            assert_eq!(v.len(), shape.iter().product::<usize>());
        }
        if let Ok((v, shape)) = msg.u8s(r) {
            assert_eq!(v.len(), shape.iter().product::<usize>());
        }
    }
    let _ = msg.kind();
}

fuzz_target!(|data: &[u8]| {
    if let Ok(msg) = decode(data) {
        check(&msg);
        let mut again = Vec::new();
        write_message(&mut again, &msg).expect("re-encoding a decoded frame");
        assert_eq!(again.len() % 8, 0, "frames are padded to 8 bytes");
        let back = decode(&again).expect("a re-encoded frame decodes");
        assert_eq!(back, msg, "decode(encode(m)) == m");
    }
});
