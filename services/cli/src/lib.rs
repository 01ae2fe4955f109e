//! The pure parts of the `bvip` tools, no Zenoh here: turning any bvip payload into JSON and JSON into a
//! payload, by the message's full name, with the contract's runtime descriptors (this file), and the
//! metrics of a guided run ([`run_metrics`]), MCAP recordings ([`recording`]) and their figures ([`plot`]), the exit statuses
//! ([`exit`]), the fuzzer of every parser and decoder ([`fuzz`]) and a soak's figures and verdict
//! ([`soak`]).

pub mod eval;
pub mod exit;
pub mod fuzz;
pub mod plot;
pub mod recording;
pub mod run_metrics;
pub mod scene;
pub mod soak;

use std::path::{Path, PathBuf};

use bvip_bus::CatalogEntry;
use bvip_msgs::{ContractError, Header};
use prost::Message;
use prost_reflect::{DescriptorPool, DeserializeOptions, DynamicMessage, SerializeOptions, Value};

/// The default map, relative to the project: a hall made for the project (`deploy/maps/make_hall.py`).
pub const DEFAULT_MAP: &str = "deploy/maps/hall.yaml";
/// Where the robot starts on the default map, m.
pub const DEFAULT_START: (f64, f64) = (3.2, 3.0);
/// The goal on the default map, m: across the hall, past its cabinet, table and pillar.
pub const DEFAULT_GOAL: (f64, f64) = (17.5, 5.0);
/// The ONNX models, relative to the project.
pub const DEFAULT_MODELS: &str = "onnx/models";

/// A project file: `rel` under the working directory when it is there (a checkout), else under the
/// project this binary was built from.
pub fn project_path(rel: &str) -> PathBuf {
    let here = PathBuf::from(rel);
    if here.exists() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

/// The encoding prefix of bvip payloads; the schema after `;` is the message's full name.
pub const PROTOBUF_ENCODING: &str = "application/protobuf";

/// Errors converting between payloads and JSON.
#[derive(Debug, thiserror::Error)]
pub enum JsonError {
    /// The message type is not in the contract.
    #[error(transparent)]
    Contract(#[from] ContractError),
    /// The payload is not a valid message of the type.
    #[error("payload is not a valid {message}: {source}")]
    Decode {
        /// Full message name.
        message: String,
        /// prost's error.
        #[source]
        source: prost::DecodeError,
    },
    /// The JSON text is not a valid message of the type.
    #[error("JSON is not a valid {message}: {source}")]
    Json {
        /// Full message name.
        message: String,
        /// serde_json's error.
        #[source]
        source: serde_json::Error,
    },
}

/// Converts payloads of any contract message to and from JSON (protobuf JSON mapping, proto field names).
pub struct JsonCodec {
    pool: DescriptorPool,
    catalog: Vec<CatalogEntry>,
}

impl JsonCodec {
    /// A codec over the whole `bvip.v1` contract.
    pub fn new() -> Result<Self, JsonError> {
        Ok(Self {
            pool: bvip_msgs::descriptor_pool()?,
            catalog: bvip_bus::catalog(),
        })
    }

    /// The message type of a payload: the schema of its encoding if it has one, else the type the catalog
    /// gives the key (relative to the robot prefix).
    pub fn message_type(&self, encoding: &str, relative_key: Option<&str>) -> Option<String> {
        if let Some(schema) = encoding
            .strip_prefix(PROTOBUF_ENCODING)
            .and_then(|rest| rest.strip_prefix(';'))
            .filter(|s| !s.is_empty())
        {
            return Some(schema.to_owned());
        }
        let entry = CatalogEntry::find(&self.catalog, relative_key?)?;
        Some(entry.message.clone())
    }

    /// The catalog this codec resolves keys with.
    pub fn catalog(&self) -> &[CatalogEntry] {
        &self.catalog
    }

    /// `payload` decoded as `message` and printed as one line of JSON.
    pub fn to_json(&self, message: &str, payload: &[u8]) -> Result<serde_json::Value, JsonError> {
        let desc = bvip_msgs::message_descriptor(&self.pool, message)?;
        let dynamic =
            DynamicMessage::decode(desc, payload).map_err(|source| JsonError::Decode {
                message: message.to_owned(),
                source,
            })?;
        let options = SerializeOptions::new()
            .use_proto_field_name(true)
            .skip_default_fields(false);
        dynamic
            .serialize_with_options(serde_json::value::Serializer, &options)
            .map_err(|source| JsonError::Json {
                message: message.to_owned(),
                source,
            })
    }

    /// `json` parsed as `message` and encoded; a missing `header` is filled with `header` when given.
    pub fn from_json(
        &self,
        message: &str,
        json: &str,
        header: Option<&Header>,
    ) -> Result<Vec<u8>, JsonError> {
        let desc = bvip_msgs::message_descriptor(&self.pool, message)?;
        let json_error = |source| JsonError::Json {
            message: message.to_owned(),
            source,
        };
        let mut de = serde_json::Deserializer::from_str(json);
        let mut dynamic = DynamicMessage::deserialize_with_options(
            desc.clone(),
            &mut de,
            &DeserializeOptions::new(),
        )
        .map_err(json_error)?;
        de.end().map_err(json_error)?;
        if let (Some(header), Some(field)) = (header, desc.get_field_by_name("header"))
            && !dynamic.has_field(&field)
            && let Some(header_desc) = field.kind().as_message().cloned()
        {
            let filled = DynamicMessage::decode(header_desc, header.encode_to_vec().as_slice())
                .map_err(|source| JsonError::Decode {
                    message: "bvip.v1.Header".to_owned(),
                    source,
                })?;
            dynamic.set_field(&field, Value::Message(filled));
        }
        Ok(dynamic.encode_to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bvip_msgs::{HeaderStamper, LeashState};
    use prost::Name;

    #[test]
    fn payload_to_json_and_back() {
        let codec = JsonCodec::new().unwrap();
        let msg = LeashState {
            header: Some(HeaderStamper::new("guide1", "base_link").stamp_at(7)),
            tension_n: 12.5,
            length_m: 1.2,
            yaw_rad: -0.3,
            slack: true,
            ..Default::default()
        };
        let json = codec
            .to_json(&LeashState::full_name(), &msg.encode_to_vec())
            .unwrap();
        assert_eq!(json["tension_n"], 12.5);
        assert_eq!(json["slack"], true);
        assert_eq!(json["header"]["robot_id"], "guide1");
        let back = codec
            .from_json(&LeashState::full_name(), &json.to_string(), None)
            .unwrap();
        assert_eq!(LeashState::decode(back.as_slice()).unwrap(), msg);
    }

    #[test]
    fn missing_header_is_filled_and_present_header_kept() {
        let codec = JsonCodec::new().unwrap();
        let header = HeaderStamper::new("guide1", "").stamp_at(99);
        let bytes = codec
            .from_json("bvip.v1.LeashState", r#"{"tension_n": 3}"#, Some(&header))
            .unwrap();
        let msg = LeashState::decode(bytes.as_slice()).unwrap();
        assert_eq!(msg.header.unwrap().stamp_ns, 99);
        let bytes = codec
            .from_json(
                "bvip.v1.LeashState",
                r#"{"header": {"seq": 5}, "tension_n": 3}"#,
                Some(&header),
            )
            .unwrap();
        assert_eq!(
            LeashState::decode(bytes.as_slice())
                .unwrap()
                .header
                .unwrap()
                .seq,
            5
        );
    }

    #[test]
    fn bad_input_names_the_type() {
        let codec = JsonCodec::new().unwrap();
        let err = codec
            .from_json("bvip.v1.LeashState", r#"{"tension": 3}"#, None)
            .unwrap_err();
        assert!(err.to_string().contains("bvip.v1.LeashState"), "{err}");
        let err = codec.to_json("bvip.v1.LeashState", &[0xff; 8]).unwrap_err();
        assert!(err.to_string().contains("bvip.v1.LeashState"), "{err}");
        assert!(codec.to_json("bvip.v1.Nope", &[]).is_err());
        assert!(
            codec
                .from_json("bvip.v1.LeashState", "{} trailing", None)
                .is_err()
        );
    }

    #[test]
    fn type_from_encoding_or_catalog() {
        let codec = JsonCodec::new().unwrap();
        assert_eq!(
            codec
                .message_type("application/protobuf;bvip.v1.Goal", None)
                .as_deref(),
            Some("bvip.v1.Goal")
        );
        assert_eq!(
            codec
                .message_type("zenoh/bytes", Some("heartbeat/gateway"))
                .as_deref(),
            Some("bvip.v1.Heartbeat")
        );
        assert_eq!(
            codec.message_type("zenoh/bytes", Some("nothing/here")),
            None
        );
    }
}
