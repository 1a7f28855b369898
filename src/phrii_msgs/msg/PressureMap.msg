# Interface pressure per contact site (one PHRII unit each).
uint8 STATE_IN_CONTACT=0
uint8 STATE_LIFTED_OFF=1
uint8 STATE_SLIPPING=2

std_msgs/Header header
string[] name                     # contact site names, as in the model config
geometry_msgs/Point[] position    # [m] site position in header.frame_id
float64[] pressure                # [Pa] normal force over the site's contact area
float64[] normal_force            # [N] never negative
float64[] tangential_force        # [N] along the site's tangent
uint8[] state                     # STATE_* per site
float64 peak_pressure             # [Pa] max over sites
bool valid                        # false: the estimate must not be used
string reason                     # why it is invalid (empty when valid)
# uncertainty, one standard deviation, first order (empty when off or invalid)
uint8 FIRST_ORDER_TRUSTED=0
uint8 FIRST_ORDER_CONTACT_TRANSITION=1   # compression within a few sigma of contact onset
uint8 FIRST_ORDER_SLIP_TRANSITION=2      # tangential force within a few sigma of the friction bound
uint8 FIRST_ORDER_CURVE_KINK=3           # a breakpoint of its curves near enough to widen a std
float64[] pressure_std            # [Pa] per site
float64[] normal_force_std        # [N] per site
float64 peak_pressure_std         # [Pa] of the site holding the peak
uint8[] first_order               # FIRST_ORDER_* per site
bool peak_ambiguous               # the two highest pressures are within a few sigma
string[] uncertainty_sources
bool uncertainty_trusted          # false: first order may be off (untrusted_because says why)
string[] untrusted_because        # why not trusted, one entry per reason, e.g. skewed:prior:..., contact_transition:<site> (docs/live.md); empty when trusted
