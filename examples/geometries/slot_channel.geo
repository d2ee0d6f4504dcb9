// A channel (0, 3) x (0, 1) with a blowing slot in the lower wall and one probe:
// a user's geometry for descriptorlqr.build_flow_model, which needs only these physical names.
h = 0.12;
Point(1) = {0, 0, 0, h};
Point(2) = {1.0, 0, 0, h / 2};
Point(3) = {1.2, 0, 0, h / 2};
Point(4) = {3, 0, 0, h};
Point(5) = {3, 1, 0, h};
Point(6) = {0, 1, 0, h};
Point(7) = {2, 0.5, 0, h};
Line(1) = {1, 2};
Line(2) = {2, 3};
Line(3) = {3, 4};
Line(4) = {4, 5};
Line(5) = {5, 6};
Line(6) = {6, 1};
Curve Loop(1) = {1, 2, 3, 4, 5, 6};
Plane Surface(1) = {1};
Point{7} In Surface{1};
Physical Curve("inflow") = {6};
Physical Curve("walls") = {1, 3, 5};
Physical Curve("slot") = {2};
Physical Curve("outflow") = {4};
Physical Point("probes") = {7};
Physical Surface("fluid") = {1};
