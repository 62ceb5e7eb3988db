# How one camera took part in a triangulated skeleton.

string name                      # camera name, as in the node's `cameras` parameter
bool used                        # its image was part of the synchronised set and was processed
uint8 state                      # one of the STATE_* values below
uint8 STATE_OK = 0
uint8 STATE_MISSING = 1          # no image in this set (camera stopped or out of sync)
uint8 STATE_STALE = 2            # images arrive but too late to be matched
uint8 STATE_BAD_CALIBRATION = 3  # camera_info or extrinsics missing or invalid, or image size != camera_info
uint8 STATE_BAD_IMAGE = 4        # unknown encoding, truncated or corrupt data
uint8 STATE_NO_PERSON = 5        # usable image, but no person was found in it
float32 mean_reprojection_error  # pixels, over the valid joints; NaN when not used
