# Every person seen in one synchronised set: published once per processed set, also when nobody is
# seen (an empty list), so "nobody there" is told apart from "node not running".
# header.stamp is the stamp of the input images; header.frame_id is the world frame.

std_msgs/Header header
Person[] people                  # ordered by track_id
uint32[] ended_track_ids         # tracks that ended at this set (their people left or were lost)
