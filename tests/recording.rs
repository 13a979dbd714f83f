//! Recording a live session: (tests to come).
