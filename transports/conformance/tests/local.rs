//! The suite against the engine's in-process `io::local` topic.

priostack_transport_conformance::conformance_suite!(
    priostack_transport_conformance::local::LocalTransport::new()
);
