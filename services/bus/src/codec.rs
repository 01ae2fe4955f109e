//! Protobuf payloads and their encodings: `application/protobuf;<full message name>`.

use bvip_msgs::BusMessage;
use zenoh::bytes::{Encoding, ZBytes};

/// Why a payload was not accepted as a message.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// The payload says it is something else.
    #[error("payload encoding is `{found}`, expected `{expected}`")]
    WrongEncoding {
        /// The encoding expected.
        expected: String,
        /// The encoding found.
        found: String,
    },
    /// The bytes are not a valid protobuf message of the type.
    #[error("not a valid {message}: {source}")]
    Protobuf {
        /// The expected message's full name.
        message: String,
        /// prost's error.
        #[source]
        source: prost::DecodeError,
    },
}

/// The encoding payloads of `M` carry.
pub fn encoding_for<M: BusMessage>() -> Encoding {
    Encoding::APPLICATION_PROTOBUF.with_schema(M::full_name())
}

/// Decodes `payload` as `M` if its encoding is `expected` or plain `application/protobuf` (for simple
/// clients that set no schema); any other encoding is refused before the bytes are looked at, so a payload
/// of another type can never be mistaken for an `M`.
pub(crate) fn decode<M: BusMessage>(
    expected: &Encoding,
    found: &Encoding,
    payload: &ZBytes,
) -> Result<M, DecodeError> {
    if found != expected && found != &Encoding::APPLICATION_PROTOBUF {
        return Err(DecodeError::WrongEncoding {
            expected: expected.to_string(),
            found: found.to_string(),
        });
    }
    M::decode(payload.to_bytes().as_ref()).map_err(|source| DecodeError::Protobuf {
        message: M::full_name(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvip_msgs::{LeashState, Vec2};
    use prost::Message;

    #[test]
    fn encoding_names_the_message() {
        assert_eq!(
            encoding_for::<LeashState>().to_string(),
            "application/protobuf;bvip.v1.LeashState"
        );
    }

    #[test]
    fn wrong_type_and_garbage_are_refused() {
        let expected = encoding_for::<LeashState>();
        let other = encoding_for::<Vec2>();
        let good = ZBytes::from(
            LeashState {
                tension_n: 3.0,
                ..Default::default()
            }
            .encode_to_vec(),
        );
        assert_eq!(
            decode::<LeashState>(&expected, &expected, &good)
                .unwrap()
                .tension_n,
            3.0
        );
        assert!(decode::<LeashState>(&expected, &Encoding::APPLICATION_PROTOBUF, &good).is_ok());
        let err = decode::<LeashState>(&expected, &other, &good).unwrap_err();
        assert!(err.to_string().contains("bvip.v1.Vec2"), "{err}");
        let garbage = ZBytes::from(vec![0xffu8; 16]);
        let err = decode::<LeashState>(&expected, &expected, &garbage).unwrap_err();
        assert!(err.to_string().contains("bvip.v1.LeashState"), "{err}");
        let err = decode::<LeashState>(&expected, &Encoding::ZENOH_BYTES, &good).unwrap_err();
        assert!(matches!(err, DecodeError::WrongEncoding { .. }));
    }
}
