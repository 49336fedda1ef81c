//! The binary batch request decoder (`POST /batch/step` with
//! `Content-Type: application/x-artisynth-batch`), through the handler's own decoder: never a
//! panic; what decodes re-encodes to the same bytes. Also the response decoder clients use.
#![no_main]

use artisynth_server::codec::binary::{decode_response, decode_step, encode_step_request};
use artisynth_server::codec::Actions;
use artisynth_server::routes::batch::decode_step_body;
use http::{header, HeaderMap, HeaderValue};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut headers = HeaderMap::new();
    headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/x-artisynth-batch"),
    );
    let via_handler = decode_step_body(&headers, data);
    match decode_step(data) {
        Ok(r) => {
            assert!(via_handler.is_ok());
            let Actions::Flat {
                data: values,
                dim,
                rows,
            } = &r.actions
            else {
                panic!("binary actions are flat");
            };
            assert_eq!(*rows, r.ids.len());
            let f32s: Vec<f32> = values.iter().map(|v| *v as f32).collect();
            let again = encode_step_request(&r.ids, &f32s, *dim, r.autoreset);
            // Equal bytes, except where a NaN's payload was quieted on the way through f64.
            assert_eq!(again.len(), data.len());
            if values.iter().all(|v| !v.is_nan()) {
                assert_eq!(&again[..], data);
            }
        }
        Err(e) => {
            assert!(via_handler.is_err());
            assert!(matches!(e.status().as_u16(), 400 | 422), "{e:?}");
        }
    }
    let _ = decode_response(data);
});
