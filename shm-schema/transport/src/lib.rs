//! iceoryx2 endpoints shared by the plant and controller processes.
