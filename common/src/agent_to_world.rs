//! Agent → world payloads (filled in with the IPC transport).
