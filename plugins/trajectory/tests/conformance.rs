//! The built library against the conformance testkit, on both shipped arms
//! (the start S is taken on the first cycle, so reset must restart from there).
priostack_testkit::conformance!(
    conforms_on_panda,
    "trajectory",
    "gain = 2.0\npeak_velocity = 0.02\nreach_tolerance = 0.02\nwaypoints = [[0.4, -0.3, 0.3], [0.4, 0.3, 0.3]]"
);
priostack_testkit::conformance!(
    conforms_on_ur5,
    "trajectory",
    "gain = 2.0\npeak_velocity = 0.05\nreach_tolerance = 0.02\nwaypoints = [[0.4, 0.2, 0.3]]\nlink = \"tool0\"",
    robot(priostack_testkit::Robot::Ur5)
);
