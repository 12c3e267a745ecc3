"""Layer 4, comm: who hears whom (geometry), what is delivered and its bytes (delivery), the
shared medium (channel), loss, latency and pose error (link), the receiver's fusion, and the
two-stage exchange of one frame (exchange) in that order."""
