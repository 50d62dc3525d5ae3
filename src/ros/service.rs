//! A ROS 2 service server on raw RustDDS endpoints that answers both request/reply layouts in
//! use, detected per request:
//!
//! - **Enhanced** (RPC over DDS "enhanced" mapping: Fast DDS / rmw_fastrtps, Jazzy's default RMW,
//!   and ros2-client's `ServiceMapping::Enhanced`): the payload is the bare CDR request; the
//!   request carries the `PID_RELATED_SAMPLE_IDENTITY` inline QoS (rmw_fastrtps puts its reply
//!   reader's GUID there, ros2-client its request writer's GUID), and the reply must carry the
//!   same identity (with the request's own sequence number where the client left it unknown) in
//!   its inline QoS.
//! - **Cyclone** (rmw_cyclonedds_cpp): no inline QoS; the payload starts with a 16-byte header
//!   `{uint64 client_guid; int64 seq}` before the CDR request, and the client drops any reply
//!   that does not start with the same 16 bytes.
//!
//! The layout is detected per request (see `decode_request`): a request whose
//! related-sample-identity names another GUID than its writer is rmw_fastrtps's (Enhanced);
//! otherwise the payload decides (a 16-byte header plus exactly one body is Cyclone's, exactly
//! one body is Enhanced: ros2-client 0.12.1's Enhanced client sends no inline QoS at all).
//! `RMW_IMPLEMENTATION=rmw_cyclonedds_cpp` only breaks a tie that real requests never produce.
//! One node thus serves clients of either RMW in the same system.
//!
//! The first reply to a new client is held until the client's reply reader is matched (the
//! reader named in the identity for Fast DDS, else any reply reader of the client's participant),
//! for at most [`MATCH_WAIT`]: a reply sent before discovery completes is lost, and `ros2 param`
//! waits for it forever.
//!
//! Malformed requests (short, wrong encapsulation, CDR that does not decode) are counted and
//! dropped; they never panic and never reach the handler.
//!
//! Large replies: a reply above one datagram (about 64 KB on loopback, 1.4 KB across
//! a 1,500-byte MTU) is sent as DATA_FRAG submessages. RustDDS 0.15.1 wrote a DATA_FRAG's inline
//! QoS as a speedy `Option` (a one-byte tag in front of the parameter list), so every fragmented
//! Enhanced-layout reply (it carries the related-sample-identity) was malformed; the vendored
//! rustdds writes the list itself (docs/upstream_patches.md), and replies of either layout arrive
//! at any size. Cyclone-layout replies carry no inline QoS (the 16-byte header in the payload is
//! what rmw_cyclonedds matches on).

use std::marker::PhantomData;
use std::time::{Duration, Instant};

use rustdds::{
    GUID, QosPolicies, QosPolicyBuilder, RepresentationIdentifier, SequenceNumber, StatusEvented,
    Timestamp, TopicKind,
    dds::adapters::no_key as adapters,
    no_key::DataWriter,
    policy::{Durability, History, Reliability},
    rpc::SampleIdentity,
    serialization::{deserialize_from_cdr_with_rep_id, to_writer_with_rep_id},
    *,
};
use serde::{Serialize, de::DeserializeOwned};

/// The 12-byte GUID prefix: identifies a DDS participant.
type GuidPrefix = [u8; 12];

fn prefix(g: &GUID) -> GuidPrefix {
    let b = g.to_bytes();
    let mut p = [0u8; 12];
    p.copy_from_slice(&b[..12]);
    p
}

/// How long a reply waits for the client's reply reader to be matched \[s\].
pub const MATCH_WAIT: Duration = Duration::from_secs(2);

/// Serialized payload bytes (after the 4-byte encapsulation header) and their encoding.
#[derive(Clone, Debug)]
pub struct RawSample {
    bytes: Vec<u8>,
    encoding: RepresentationIdentifier,
}

/// Passes payload bytes through unchanged (for the raw reader and writer).
pub struct RawAdapter;

const ENCODINGS: [RepresentationIdentifier; 2] = [
    RepresentationIdentifier::CDR_LE,
    RepresentationIdentifier::CDR_BE,
];

impl adapters::DeserializerAdapter<RawSample> for RawAdapter {
    type Error = std::convert::Infallible;
    type Decoded = RawSample;
    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &ENCODINGS
    }
    fn transform_decoded(decoded: RawSample) -> RawSample {
        decoded
    }
}

/// Decoder for [`RawAdapter`].
#[derive(Clone)]
pub struct RawDecoder;

impl<'de> adapters::Decode<'de, RawSample> for RawDecoder {
    type Error = std::convert::Infallible;
    fn decode_bytes(
        self,
        input_bytes: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<RawSample, Self::Error> {
        Ok(RawSample {
            bytes: input_bytes.to_vec(),
            encoding,
        })
    }
}

impl adapters::DefaultDecoder<RawSample> for RawAdapter {
    type Decoder = RawDecoder;
    const DECODER: RawDecoder = RawDecoder;
}

impl adapters::SerializerAdapter<RawSample> for RawAdapter {
    type Error = std::convert::Infallible;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(value: &RawSample) -> Result<bytes::Bytes, Self::Error> {
        Ok(bytes::Bytes::copy_from_slice(&value.bytes))
    }
}

/// The request/reply layout of one request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// Fast DDS / ros2-client `ServiceMapping::Enhanced`.
    Enhanced,
    /// rmw_cyclonedds_cpp (`ServiceMapping::Cyclone`).
    Cyclone,
}

/// What is needed to answer one request.
#[derive(Clone, Debug)]
pub struct RequestToken {
    /// The layout the reply must use.
    pub layout: Layout,
    identity: SampleIdentity,
    cyclone_header: (u64, i64),
    client: GuidPrefix,
    /// The client's reply reader, where the request names it (Fast DDS).
    reply_reader: Option<GUID>,
}

/// A decoded request, or why it was dropped.
pub enum Incoming<Req> {
    /// A request to answer.
    Request(RequestToken, Req),
    /// A malformed request (counted, never answered).
    Malformed(String),
}

struct Pending {
    token: RequestToken,
    payload: Vec<u8>,
    deadline: Instant,
}

/// Counters of one server (for diagnostics and tests).
#[derive(Clone, Copy, Debug, Default)]
pub struct ServerStats {
    /// Requests answered.
    pub answered: u64,
    /// Requests dropped as malformed.
    pub malformed: u64,
    /// Replies sent after [`MATCH_WAIT`] without a matched reply reader.
    pub unmatched_replies: u64,
}

/// A request payload as it arrived: every byte after the 4-byte encapsulation header.
///
/// Deserialised by reading bytes until the CDR input ends (the deserializer reports the end as
/// an error, which here only means "done"), so that the request reader can be a ros2-client
/// [`Subscription`](ros2_client::Subscription): ros2-client then lists it among the node's
/// readers in `ros_discovery_info`, where `ros2 node info` finds the node's services. The
/// encapsulation's byte order is not visible through that API: bodies are decoded as
/// little-endian, which every ROS 2 RMW on a little-endian host writes.
#[derive(Clone, Debug, Default)]
pub struct RawBody(pub Vec<u8>);

impl<'de> serde::Deserialize<'de> for RawBody {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Bytes;
        impl<'de> serde::de::Visitor<'de> for Bytes {
            type Value = RawBody;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("the raw bytes of a request")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<RawBody, A::Error> {
                let mut out = Vec::new();
                while let Ok(Some(b)) = seq.next_element::<u8>() {
                    out.push(b);
                }
                Ok(RawBody(out))
            }
        }
        d.deserialize_tuple(usize::MAX, Bytes)
    }
}

/// One service: a request reader and a reply writer on `rq/<name>Request` / `rr/<name>Reply`.
///
/// The request reader is created through the ros2-client node, so the node's entry in
/// `ros_discovery_info` lists it (and `ros2 node info` the service). The reply writer is a raw
/// RustDDS writer: replies need the related-sample-identity inline QoS and a single-reader
/// target, which ros2-client's public `Publisher` cannot write; ROS 2 tools take a node's
/// services from its readers only, so the listing is complete without it.
pub struct Server<Req, Resp> {
    name: String,
    reader: ros2_client::Subscription<RawBody>,
    writer: DataWriter<RawSample, RawAdapter>,
    pending: Vec<Pending>,
    matched: Vec<GUID>,
    stats: ServerStats,
    _types: PhantomData<fn(Req) -> Resp>,
}

/// The QoS of the service endpoints: reliable and volatile as `rmw_qos_profile_services_default`,
/// but keep last 1000 rather than 10: every client's reply reader sees every reply on the topic,
/// and with a depth of 10 a reader that acknowledges late (8 clients hammering) lost replies
/// that had been overwritten in the writer's history before it received them.
pub fn service_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable {
            max_blocking_time: rustdds::Duration::from_millis(100),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1000 })
        .build()
}

/// A service whose endpoints could not be created.
#[derive(Debug, thiserror::Error)]
#[error("service {service}: {message}")]
pub struct ServiceError {
    /// The service name.
    pub service: String,
    /// What DDS or ros2-client said.
    pub message: String,
}

impl<Req: DeserializeOwned, Resp: Serialize + Default> Server<Req, Resp> {
    /// Creates the endpoints for the service `service_name` (fully qualified, e.g.
    /// `/otm_sim/get_parameters`) of type `package/srv/Type`.
    pub fn new(
        participant: &DomainParticipant,
        publisher: &rustdds::Publisher,
        node: &mut ros2_client::Node,
        service_name: &str,
        package: &str,
        type_name: &str,
    ) -> Result<Self, ServiceError> {
        let err = |e: &dyn std::fmt::Display| ServiceError {
            service: service_name.to_owned(),
            message: e.to_string(),
        };
        let qos = service_qos();
        let trimmed = service_name.trim_start_matches('/');
        let rq = participant
            .create_topic(
                format!("rq/{trimmed}Request"),
                format!("{package}::srv::dds_::{type_name}_Request_"),
                &qos,
                TopicKind::NoKey,
            )
            .map_err(|e| err(&e))?;
        let rr = participant
            .create_topic(
                format!("rr/{trimmed}Reply"),
                format!("{package}::srv::dds_::{type_name}_Response_"),
                &qos,
                TopicKind::NoKey,
            )
            .map_err(|e| err(&e))?;
        // The topic carries the QoS (None: the topic's).
        let reader = node
            .create_subscription::<RawBody>(&rq, None)
            .map_err(|e| err(&e))?;
        let writer = publisher
            .create_datawriter_no_key::<RawSample, RawAdapter>(&rr, Some(qos))
            .map_err(|e| err(&e))?;
        Ok(Self {
            name: service_name.to_owned(),
            reader,
            writer,
            pending: Vec::new(),
            matched: Vec::new(),
            stats: ServerStats::default(),
            _types: PhantomData,
        })
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// GUIDs of the request reader and the reply writer (for the ROS graph).
    pub fn guids(&self) -> (GUID, GUID) {
        (self.reader.guid(), self.writer.guid())
    }

    /// The counters.
    pub fn stats(&self) -> ServerStats {
        self.stats
    }

    /// Takes the next request, if any (bounded: call in a loop until `None`).
    pub fn take(&mut self) -> Option<Incoming<Req>> {
        let (body, info) = match self.reader.take() {
            Ok(Some(x)) => x,
            Ok(None) => return None,
            Err(e) => {
                self.stats.malformed += 1;
                return Some(Incoming::Malformed(format!("{}: {e}", self.name)));
            }
        };
        let writer_guid = GUID::from(info.publisher_gid());
        let seq = info.sequence_number();
        let related = info.related_request_id().map(SampleIdentity::from);
        let sample = RawSample {
            bytes: body.0,
            encoding: RepresentationIdentifier::CDR_LE,
        };
        match decode_request::<Req>(&sample, writer_guid, seq, related) {
            Ok((token, req)) => Some(Incoming::Request(token, req)),
            Err(problem) => {
                self.stats.malformed += 1;
                Some(Incoming::Malformed(format!("{}: {problem}", self.name)))
            }
        }
    }

    /// Queues the reply to a request; it is written as soon as the client's reply reader is
    /// matched (or after [`MATCH_WAIT`]). Call [`Self::flush`] regularly.
    pub fn reply(&mut self, token: RequestToken, response: &Resp) {
        let payload = match encode_reply(&token, response) {
            Ok(p) => p,
            Err(e) => {
                // Our own message types always serialise; a failure here is a bug, reported once.
                eprintln!("{}: cannot serialise the reply: {e}", self.name);
                return;
            }
        };
        self.pending.push(Pending {
            token,
            payload,
            deadline: Instant::now() + MATCH_WAIT,
        });
        self.flush();
    }

    /// Writes the held replies whose client reply reader is now matched (or whose wait ran out),
    /// keeping the order per client. Returns how many are still held.
    pub fn flush(&mut self) -> usize {
        self.update_matches();
        if self.pending.is_empty() {
            return 0;
        }
        let matched = std::mem::take(&mut self.matched);
        let now = Instant::now();
        let mut blocked: Vec<GuidPrefix> = Vec::new();
        let mut keep = Vec::new();
        for p in std::mem::take(&mut self.pending) {
            let is_matched = match p.token.reply_reader {
                Some(r) if matched.contains(&r) => true,
                _ => matched.iter().any(|g| prefix(g) == p.token.client),
            };
            let timed_out = now >= p.deadline;
            if blocked.contains(&p.token.client) || !(is_matched || timed_out) {
                blocked.push(p.token.client);
                keep.push(p);
                continue;
            }
            if !is_matched {
                self.stats.unmatched_replies += 1;
            }
            self.write(p, &matched);
        }
        self.pending = keep;
        self.matched = matched;
        self.pending.len()
    }

    /// Follows the reply writer's publication-matched events (the set of matched reply readers).
    fn update_matches(&mut self) {
        // Bounded: the status channel holds what happened since the last call.
        for _ in 0..10_000 {
            let Some(status) = self.writer.try_recv_status() else {
                break;
            };
            if let DataWriterStatus::PublicationMatched {
                current, reader, ..
            } = status
            {
                if current.count_change() > 0 {
                    if !self.matched.contains(&reader) {
                        self.matched.push(reader);
                    }
                } else if current.count_change() < 0 {
                    self.matched.retain(|g| *g != reader);
                }
            }
        }
    }

    /// Writes one reply. It goes to the client's reply reader alone when that reader is known
    /// (named by Fast DDS, or the only matched reply reader of the client's participant): every
    /// client's reader is on the same reply topic, and broadcasting each reply to all of them
    /// makes a busy client's keep-last reader history overflow with other clients' replies.
    fn write(&mut self, p: Pending, matched: &[GUID]) {
        let target = match p.token.reply_reader {
            Some(r) if matched.contains(&r) => Some(r),
            _ => {
                let mut same = matched.iter().filter(|g| prefix(g) == p.token.client);
                match (same.next(), same.next()) {
                    (Some(g), None) => Some(*g),
                    _ => None,
                }
            }
        };
        let mut options = WriteOptionsBuilder::new().source_timestamp(Timestamp::now());
        // Cyclone layout: no inline QoS (the payload header identifies the request).
        if p.token.layout == Layout::Enhanced {
            options = options.related_sample_identity(p.token.identity);
        }
        if let Some(reader) = target {
            options = options.to_single_reader(reader);
        }
        let options = options.build();
        let sample = RawSample {
            bytes: p.payload,
            encoding: RepresentationIdentifier::CDR_LE,
        };
        match self.writer.write_with_options(sample, options) {
            Ok(_) => self.stats.answered += 1,
            Err(e) => eprintln!("{}: reply not written: {e:?}", self.name),
        }
    }
}

/// Decodes `bytes` as a whole `T`: every byte used except up to 3 bytes of final CDR padding.
fn decode_exact<T: DeserializeOwned>(
    bytes: &[u8],
    enc: RepresentationIdentifier,
) -> Result<T, String> {
    let (v, used) = deserialize_from_cdr_with_rep_id::<T>(bytes, enc).map_err(|e| e.to_string())?;
    if bytes.len() - used.min(bytes.len()) > 3 {
        return Err(format!(
            "{} bytes left over after the body ({used} of {})",
            bytes.len() - used,
            bytes.len()
        ));
    }
    Ok(v)
}

/// Detects the layout of one request and decodes it.
///
/// - The request names a GUID other than its writer's in the related-sample-identity inline
///   QoS: rmw_fastrtps (it names its reply reader there) -> Enhanced.
/// - Otherwise the payload decides: Cyclone if it is a 16-byte header followed by exactly one
///   request body, Enhanced if it is exactly one request body (ros2-client's Enhanced client
///   sends no inline QoS at all). Both shapes cannot hold for one payload of a real request
///   (the lengths differ by the 16 header bytes and every body here fixes its own length);
///   should both decode, the Cyclone layout wins when `RMW_IMPLEMENTATION` names
///   rmw_cyclonedds_cpp, else Enhanced.
fn decode_request<Req: DeserializeOwned>(
    sample: &RawSample,
    writer_guid: GUID,
    seq: i64,
    related: Option<SampleIdentity>,
) -> Result<(RequestToken, Req), String> {
    let enc = sample.encoding;
    let bytes = &sample.bytes;
    let own = SampleIdentity {
        writer_guid,
        sequence_number: SequenceNumber::from(seq),
    };
    let enhanced = |identity: SampleIdentity, reply_reader: Option<GUID>, req: Req| {
        (
            RequestToken {
                layout: Layout::Enhanced,
                identity,
                cyclone_header: (0, 0),
                client: prefix(&writer_guid),
                reply_reader,
            },
            req,
        )
    };
    if let Some(mut identity) = related
        && identity.writer_guid != writer_guid
    {
        if identity.sequence_number == SequenceNumber::UNKNOWN {
            identity.sequence_number = SequenceNumber::from(seq);
        }
        let req = decode_exact::<Req>(bytes, enc)
            .map_err(|e| format!("Enhanced-layout request does not decode: {e}"))?;
        return Ok(enhanced(identity, Some(identity.writer_guid), req));
    }
    let cyclone = if bytes.len() >= 16 {
        deserialize_from_cdr_with_rep_id::<(u64, i64)>(&bytes[..16], enc)
            .map_err(|e| e.to_string())
            // The header is 8-aligned, so the body's CDR alignment is unchanged.
            .and_then(|(h, _)| decode_exact::<Req>(&bytes[16..], enc).map(|r| (h, r)))
    } else {
        Err(format!(
            "{} bytes, shorter than the 16-byte header",
            bytes.len()
        ))
    };
    let plain = decode_exact::<Req>(bytes, enc);
    let prefer_cyclone =
        std::env::var("RMW_IMPLEMENTATION").is_ok_and(|v| v.trim() == "rmw_cyclonedds_cpp");
    let identity = related.unwrap_or(own);
    match (cyclone, plain) {
        (Ok((header, req)), Err(_)) => Ok(cyclone_token(header, writer_guid, own, req)),
        (Ok((header, req)), Ok(_)) if prefer_cyclone => {
            Ok(cyclone_token(header, writer_guid, own, req))
        }
        (_, Ok(req)) => Ok(enhanced(identity, None, req)),
        (Err(c), Err(e)) => Err(format!(
            "neither layout decodes: as Cyclone ({c}); as Enhanced ({e})"
        )),
    }
}

/// [`decode_request`] of a payload from an unknown writer, as the fuzzers drive it (no inline
/// QoS: the payload alone decides the layout).
#[cfg(test)]
pub(crate) fn fuzz_decode<Req: DeserializeOwned>(bytes: &[u8]) -> Result<Req, String> {
    let sample = RawSample {
        bytes: bytes.to_vec(),
        encoding: RepresentationIdentifier::CDR_LE,
    };
    decode_request::<Req>(&sample, GUID::GUID_UNKNOWN, 1, None).map(|(_, r)| r)
}

fn cyclone_token<Req>(
    header: (u64, i64),
    writer_guid: GUID,
    own: SampleIdentity,
    req: Req,
) -> (RequestToken, Req) {
    (
        RequestToken {
            layout: Layout::Cyclone,
            identity: own,
            cyclone_header: header,
            client: prefix(&writer_guid),
            reply_reader: None,
        },
        req,
    )
}

fn encode_reply<Resp: Serialize>(token: &RequestToken, response: &Resp) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    if token.layout == Layout::Cyclone {
        to_writer_with_rep_id(
            &mut out,
            &token.cyclone_header,
            RepresentationIdentifier::CDR_LE,
        )
        .map_err(|e| e.to_string())?;
    }
    to_writer_with_rep_id(&mut out, response, RepresentationIdentifier::CDR_LE)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn guid(last: u8) -> GUID {
        let mut b = [7u8; 16];
        b[15] = last;
        GUID::from_bytes(b)
    }

    #[test]
    fn cyclone_header_is_echoed_and_body_follows() {
        let mut payload = Vec::new();
        to_writer_with_rep_id(
            &mut payload,
            &(0x1122_3344_5566_7788u64, 5i64),
            RepresentationIdentifier::CDR_LE,
        )
        .unwrap();
        to_writer_with_rep_id(
            &mut payload,
            &vec!["kappa".to_string()],
            RepresentationIdentifier::CDR_LE,
        )
        .unwrap();
        let sample = RawSample {
            bytes: payload,
            encoding: RepresentationIdentifier::CDR_LE,
        };
        let (token, req) = decode_request::<Vec<String>>(&sample, guid(1), 9, None).unwrap();
        assert_eq!(token.layout, Layout::Cyclone);
        assert_eq!(req, ["kappa"]);
        let reply = encode_reply(&token, &7u8).unwrap();
        assert_eq!(&reply[..16], &sample.bytes[..16]);
        assert_eq!(reply[16], 7);
    }

    #[test]
    fn enhanced_identity_with_unknown_sequence_number_is_patched() {
        let mut payload = Vec::new();
        to_writer_with_rep_id(&mut payload, &3u32, RepresentationIdentifier::CDR_LE).unwrap();
        let sample = RawSample {
            bytes: payload,
            encoding: RepresentationIdentifier::CDR_LE,
        };
        let related = SampleIdentity {
            writer_guid: guid(2),
            sequence_number: SequenceNumber::UNKNOWN,
        };
        let (token, req) = decode_request::<u32>(&sample, guid(1), 42, Some(related)).unwrap();
        assert_eq!(req, 3);
        assert_eq!(token.layout, Layout::Enhanced);
        assert_eq!(token.identity.sequence_number, SequenceNumber::from(42i64));
        assert_eq!(token.reply_reader, Some(guid(2)));
        assert_eq!(encode_reply(&token, &1u8).unwrap(), [1]);
    }

    #[test]
    fn raw_body_takes_every_byte_as_it_came() {
        for len in [0usize, 1, 3, 16, 17, 1000] {
            let bytes: Vec<u8> = (0..len).map(|i| (i * 7 % 256) as u8).collect();
            for enc in ENCODINGS {
                let (body, used) =
                    deserialize_from_cdr_with_rep_id::<RawBody>(&bytes, enc).unwrap();
                assert_eq!(body.0, bytes, "{len} bytes");
                assert_eq!(used, len);
            }
        }
    }

    #[test]
    fn malformed_requests_are_errors_not_panics() {
        let short = RawSample {
            bytes: vec![1, 2, 3],
            encoding: RepresentationIdentifier::CDR_LE,
        };
        assert!(decode_request::<u32>(&short, guid(1), 1, None).is_err());
        // A string length that runs past the end.
        let mut bad = vec![0u8; 16];
        bad.extend_from_slice(&[0xff, 0xff, 0xff, 0x7f, b'a']);
        let bad = RawSample {
            bytes: bad,
            encoding: RepresentationIdentifier::CDR_LE,
        };
        assert!(decode_request::<Vec<String>>(&bad, guid(1), 1, None).is_err());
        let garbage = RawSample {
            bytes: (0..=255u8).collect(),
            encoding: RepresentationIdentifier::CDR_LE,
        };
        let _ = decode_request::<Vec<String>>(&garbage, guid(1), 1, None);
    }
}
