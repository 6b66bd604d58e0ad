# Street clutter of the synthetic generator (synthesize_spd --clutter-config), keys and meaning in
# include/dh_vlm/sim/clutter.h; these are the built-in defaults. Spacings are mean along-road gaps
# (m) between items on one roadside, 0 turns a kind off; chances are per roadside. Chosen with
# cloud_stats' cluster table against the DAIR-V2X-C development subset.
enabled: true
length: 160.0            # clutter along each arm out to this distance from the junction centre (m)
corner_clearance: 3.0    # square |x|,|y| < crosswalk far edge + this stays free (m)
lane_margin: 0.6         # lane areas grow by this before clutter may stand (m)
tree_spacing: 10.0
tree_height_min: 6.0
tree_height_max: 14.0
crown_width_min: 2.0
crown_width_max: 6.5
crown_clumps: 6          # most porous clumps per crown layer
bush_spacing: 9.0
bush_size_max: 2.5
shrub_bed_spacing: 7.0
hedge_chance: 0.4
fence_chance: 0.5
guard_rail_chance: 0.3
post_spacing: 2.5
light_spacing: 32.0
sign_spacing: 25.0
traffic_light_chance: 0.9
furniture_spacing: 12.0
bollard_spacing: 25.0
bike_row_spacing: 35.0
bike_row_max: 10
facades: true
