//! The built library against the conformance testkit, on both shipped arms.
priostack_testkit::conformance!(
    conforms_on_panda,
    "contact",
    "gain = 5e-6\nactivation = { on = 400.0, full = 800.0 }"
);
priostack_testkit::conformance!(
    conforms_on_ur5,
    "contact",
    "gain = 5e-6\nactivation = { on = 400.0, full = 800.0 }",
    robot(priostack_testkit::Robot::Ur5)
);
