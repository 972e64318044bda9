# Front camera (and the paper's left/right cameras yawed by +-side_yaw_deg).
width: 256
height: 144
hfov_deg: 90.0
mount_height_m: 1.5
pitch_deg: 8.0              # downward; puts the horizon above the ROI
side_yaw_deg: 3.0           # gamma of the paper's Eq. 3cam
texture_resolution_m: 0.1   # metres per pixel of the ground texture the cameras sample
roi_top: 2                  # ROI starts this many rows below the horizon
roi_height: 59              # the paper's 59 x 255 region of interest
roi_width: 255
