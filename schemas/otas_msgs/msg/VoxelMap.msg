# An OTAS Spatial voxel map: per voxel its point in the world frame (the centroid of the points that
# fell in it, or its centre: the preset's spatial.voxel_position), its L2-normalised language vector
# (the mean of the pooled vectors of its points), mean colour and point count. Enough to answer new
# prompts (otas-logs query) with the text encoder alone.
std_msgs/Header header    # frame_id: the world frame; stamp: the last keyframe's
float32 voxel_size_m
uint32 voxels             # V
uint32 embed_dim          # E
float32[] centers         # V*3 (x, y, z) metres, row-major: each voxel's point
float32[] features        # V*E, row-major
uint8[] colors            # V*3 (r, g, b)
uint32[] counts           # V
string language_model     # the model whose text encoder these vectors answer to
