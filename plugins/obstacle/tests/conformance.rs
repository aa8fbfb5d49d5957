//! The built library against the conformance testkit, on both shipped arms.
priostack_testkit::conformance!(
    conforms_on_panda,
    "obstacle",
    "gain = 0.16\nactivation = { full = 0.2, off = 0.3 }"
);
priostack_testkit::conformance!(
    conforms_on_ur5,
    "obstacle",
    "gain = 0.16\nactivation = { full = 0.2, off = 0.3 }",
    robot(priostack_testkit::Robot::Ur5)
);
