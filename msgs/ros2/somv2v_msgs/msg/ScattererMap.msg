# ScaR's prediction for one link and the channel model's sampled scatterers (somv2v msgs.ScattererMap)
std_msgs/Header header
string link
string tx
string rx
uint32 grid                  # density is grid x grid, row-major: [ix * grid + iy], ix along x from box xmin
float32[] density            # scatterers / m^2
float64[4] box               # xmin, ymin, xmax, ymax (m, in header.frame_id: world, or world_yaw/<deg>)
uint32 feature_grid          # features is 3 x feature_grid x feature_grid (density, max height, position encoding)
float32[] features
uint32 n_valid
float64[4] tx_pose           # x, y, z, yaw
float64[4] rx_pose
float64[3] tx_velocity
float64[3] rx_velocity
float32[] scatterers         # K x 3, in header.frame_id (as box)
uint8[] scatterer_class      # 0 static, 1 dynamic, 2 unknown
int32[] scatterer_cluster    # -1 = none
somv2v_msgs/Source[] sources
