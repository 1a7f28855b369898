# Displacement of each robot attachment link relative to the bone it rests on,
# from the reference (unloaded) configuration.
std_msgs/Header header
string[] link                        # attachment link names
string[] reference_frame             # bone frame each link is expressed in
geometry_msgs/Vector3[] translation  # [m] in the bone frame
geometry_msgs/Vector3[] rotation     # [rad] rotation vector in the bone frame (2D: z only)
bool valid                           # false: the estimate must not be used
string reason                        # why it is invalid (empty when valid)
# inputs this estimate was computed from (for tracing and offline comparison)
float64 input_torque                 # [N m] MCP torque, + = extension
string[] strap_name
float64[] strap_tension              # [N] strap tensions used
# uncertainty, one standard deviation per component, first order through the solved
# equilibrium (empty when the node's uncertainty is off or the estimate is invalid)
geometry_msgs/Vector3[] translation_std  # [m] per link
geometry_msgs/Vector3[] rotation_std     # [rad] per link
string[] uncertainty_sources             # what was propagated, e.g. map:k_dorsum, prior:..., input:...
bool uncertainty_trusted                 # false: first order may be off (untrusted_because says why)
string[] untrusted_because               # why not trusted, one entry per reason, e.g. skewed:prior:..., contact_transition:<site> (docs/live.md); empty when trusted
