# One link's channel at one frame (somv2v msgs.ChannelState). Paths are parallel arrays.
std_msgs/Header header
string link
string tx
string rx
float64[] delay_s
float32[] gain_re            # complex path gain (linear amplitude), real part
float32[] gain_im
float64[] doppler_hz
uint8[] kind                 # 0 LoS, 1 ground, 2 static NLoS, 3 dynamic NLoS (4-255 reserved: a reader takes them as unknown)
float64 distance_m
float64 k_factor_db          # -inf when the LiDAR sees the line of sight blocked, +inf for LoS only
float64 rms_delay_spread_s
float64 doppler_spread_hz
float64 path_gain_db
somv2v_msgs/Source[] sources
