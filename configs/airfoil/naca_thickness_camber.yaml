# Table II/III: thickness and camber (% chord) are the state variables; p and alpha fixed.
axes: [thickness, camber]
lower: [10.0, 0.0]
upper: [18.0, 5.0]
camber_position: 0.4
alpha_deg: 0.0
