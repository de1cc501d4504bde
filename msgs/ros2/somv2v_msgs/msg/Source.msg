# One LiDAR scan a derived message came from (somv2v msgs.Source)
string vehicle
int64 stamp_ns
uint32 seq
int64 pub_time_ns
