# The paper's projection (t4m.geometry.MapProjector): every cell takes the feature of the highest pixel that
# reaches it (the max-height winner). Found before the frames are encoded; no gradient reaches depth or pose.
_target_: t4m.geometry.MapProjector
map_size: ${data.map_size}
resolution: ${data.resolution}
ceiling_margin: 0.5   # metres above the camera beyond which points are ceiling outliers
camera: ${oc.select:data.camera,pinhole}   # the frames' camera: pinhole | equirect (panoramas; intrinsics unread)
