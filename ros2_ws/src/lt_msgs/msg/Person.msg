# One tracked person of a synchronised set (see People.msg).
#
# ROS4HRI (REP-155) names a body by a unique string id and publishes each body on topics of its own
# (/humans/bodies/<id>/...); here every person of a set travels in one message, so a consumer sees
# a consistent snapshot of the room. body_id is REP-155's form of the same identity.

uint32 track_id                  # stable over time while the person is tracked (>= 1, never reused)
string body_id                   # "b<track_id>", the REP-155 style body id
Skeleton3D skeleton              # the person's 3D joints (its header equals People.header)
