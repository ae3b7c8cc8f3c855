# OTAS token alignment of one camera frame: the d x d cluster label map and the k pooled,
# L2-normalised language vectors. Enough to answer new prompts without re-encoding the image.
std_msgs/Header header    # the source image's header (stamp and camera frame_id)
uint32 image_width        # the source image, for upsampling masks to it
uint32 image_height
uint32 grid_size          # d: labels is d x d
uint32 clusters           # k
uint32 embed_dim          # E: length of each pooled vector (512 for CLIP ViT-B/16)
uint8[] labels            # d*d cluster ids, row-major, row 0 at the image top
float32[] pooled          # k*E, row-major; all-zero rows for clusters that own no cell
string language_model     # the model whose text encoder these vectors answer to
