//! World → agent payloads (filled in with the IPC transport).
