// Where pixel q's ray meets the plane of pixel `from` (its unit normal and depth, camera frame):
// the ray of a pixel is K^-1 (x, y, 1), given by the first two rows of K^-1 (the third is 0 0 1).
// 0 where the ray does not meet the plane in front of the camera.
float depth_on_plane(vec4 kinv0, vec4 kinv1, vec4 from_plane, ivec2 from, ivec2 q) {
  vec3 ray = vec3(kinv0.x * float(q.x) + kinv0.y * float(q.y) + kinv0.z,
                  kinv1.x * float(q.x) + kinv1.y * float(q.y) + kinv1.z, 1.0);
  vec3 from_ray = vec3(kinv0.x * float(from.x) + kinv0.y * float(from.y) + kinv0.z,
                       kinv1.x * float(from.x) + kinv1.y * float(from.y) + kinv1.z, 1.0);
  float offset = from_plane.x * from_plane.w * from_ray.x + from_plane.y * from_plane.w * from_ray.y +
                 from_plane.z * from_plane.w * from_ray.z;
  float along = from_plane.x * ray.x + from_plane.y * ray.y + from_plane.z * ray.z;
  return along < 0.0 ? offset / along : 0.0;
}
