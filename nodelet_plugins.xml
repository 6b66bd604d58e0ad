<library path="lib/libdh_vlm_ros">
</library>
