// Label lists of DAIR-V2X / V2X-Seq-SPD: tolerant reader and SPD-layout writer.
#include "dh_vlm/data/labels.h"

#include "dh_vlm/common/error.h"
#include "json_util.h"

namespace dh_vlm
{
namespace data
{
using detail::Json;

namespace
{
std::int64_t timestampOrAbsent(const Json& obj, const std::string& key, const std::string& path,
                               const std::string& parent)
{
  if (!detail::hasMember(obj, key))
    return -1;
  const Json& v = obj.at(key);
  if (v.is_string() && (v.get<std::string>().empty() || v.get<std::string>() == "-1"))
    return -1;
  return detail::toTimestampUs(v, path, detail::joinField(parent, key));
}

// "-1" marks an absent id in cooperative labels; it is kept as the empty string.
std::string idOrAbsent(const Json& obj, const std::string& key, const std::string& path, const std::string& parent)
{
  const std::string s = detail::optionalStringAt(obj, key, path, parent);
  return s == "-1" ? std::string() : s;
}

Label parseLabel(const Json& obj, const std::string& path, const std::string& parent)
{
  if (!obj.is_object())
    throw Error(path, parent, "expected a JSON object");
  Label l;
  l.token = detail::optionalStringAt(obj, "token", path, parent);
  l.type_name = detail::stringAt(obj, "type", path, parent);
  l.type = parseObjectClass(l.type_name);
  l.track_id = detail::optionalStringAt(obj, "track_id", path, parent);
  if (detail::hasMember(obj, "truncated_state"))
    l.truncated_state = detail::toInt(obj.at("truncated_state"), path, detail::joinField(parent, "truncated_state"));
  if (detail::hasMember(obj, "occluded_state"))
    l.occluded_state = detail::toInt(obj.at("occluded_state"), path, detail::joinField(parent, "occluded_state"));
  if (detail::hasMember(obj, "alpha"))
    l.alpha = detail::toNumber(obj.at("alpha"), path, detail::joinField(parent, "alpha"));
  if (detail::hasMember(obj, "2d_box"))
  {
    const Json& b = obj.at("2d_box");
    const std::string f = detail::joinField(parent, "2d_box");
    l.box_2d.xmin = detail::numberAt(b, "xmin", path, f);
    l.box_2d.ymin = detail::numberAt(b, "ymin", path, f);
    l.box_2d.xmax = detail::numberAt(b, "xmax", path, f);
    l.box_2d.ymax = detail::numberAt(b, "ymax", path, f);
  }
  const std::string fd = detail::joinField(parent, "3d_dimensions");
  const Json& dims = detail::member(obj, "3d_dimensions", path, parent);
  l.box.h = detail::numberAt(dims, "h", path, fd);
  l.box.w = detail::numberAt(dims, "w", path, fd);
  l.box.l = detail::numberAt(dims, "l", path, fd);
  const std::string fl = detail::joinField(parent, "3d_location");
  const Json& loc = detail::member(obj, "3d_location", path, parent);
  l.box.center = Eigen::Vector3d(detail::numberAt(loc, "x", path, fl), detail::numberAt(loc, "y", path, fl),
                                 detail::numberAt(loc, "z", path, fl));
  if (detail::hasMember(obj, "world_8_points"))
  {
    const Eigen::MatrixXd m =
        detail::toMatrix(obj.at("world_8_points"), 8, 3, path, detail::joinField(parent, "world_8_points"));
    for (int r = 0; r < 8; ++r)
      l.world_8_points.push_back(m.row(r).transpose());
  }
  // label_world boxes are defined by their corners; everywhere else the yaw is required.
  if (detail::hasMember(obj, "rotation") || l.world_8_points.empty())
    l.box.yaw = detail::numberAt(obj, "rotation", path, parent);

  if (detail::hasMember(obj, "from_side"))
  {
    l.has_cooperative = true;
    CooperativeLabelInfo& c = l.cooperative;
    c.from_side = detail::stringAt(obj, "from_side", path, parent);
    c.veh_pointcloud_timestamp_us = timestampOrAbsent(obj, "veh_pointcloud_timestamp", path, parent);
    c.inf_pointcloud_timestamp_us = timestampOrAbsent(obj, "inf_pointcloud_timestamp", path, parent);
    c.veh_frame_id = idOrAbsent(obj, "veh_frame_id", path, parent);
    c.inf_frame_id = idOrAbsent(obj, "inf_frame_id", path, parent);
    c.veh_track_id = idOrAbsent(obj, "veh_track_id", path, parent);
    c.inf_track_id = idOrAbsent(obj, "inf_track_id", path, parent);
    c.veh_token = idOrAbsent(obj, "veh_token", path, parent);
    c.inf_token = idOrAbsent(obj, "inf_token", path, parent);
  }
  return l;
}

std::string absentAsMinusOne(const std::string& s)
{
  return s.empty() ? std::string("-1") : s;
}

std::string timestampText(std::int64_t us)
{
  return us < 0 ? std::string("-1") : std::to_string(us);
}
}  // namespace

std::vector<Label> readLabels(const std::string& path)
{
  const Json j = detail::readJsonFile(path);
  if (!j.is_array())
    throw Error(path, "", "expected a JSON list of labels");
  std::vector<Label> out;
  out.reserve(j.size());
  for (std::size_t i = 0; i < j.size(); ++i)
    out.push_back(parseLabel(j[i], path, detail::indexField("", i)));
  return out;
}

void writeLabels(const std::string& path, const std::vector<Label>& labels)
{
  Json list = Json::array();
  for (const Label& l : labels)
  {
    Json o;
    o["token"] = l.token;
    o["type"] = l.type_name.empty() ? objectClassName(l.type) : l.type_name;
    o["track_id"] = l.track_id;
    o["truncated_state"] = l.truncated_state;
    o["occluded_state"] = l.occluded_state;
    o["alpha"] = l.alpha;
    o["2d_box"] = {{"xmin", l.box_2d.xmin}, {"ymin", l.box_2d.ymin}, {"xmax", l.box_2d.xmax}, {"ymax", l.box_2d.ymax}};
    o["3d_dimensions"] = {{"h", l.box.h}, {"w", l.box.w}, {"l", l.box.l}};
    o["3d_location"] = {{"x", l.box.center.x()}, {"y", l.box.center.y()}, {"z", l.box.center.z()}};
    o["rotation"] = l.box.yaw;
    if (!l.world_8_points.empty())
    {
      Json pts = Json::array();
      for (const auto& p : l.world_8_points)
        pts.push_back({p.x(), p.y(), p.z()});
      o["world_8_points"] = pts;
    }
    if (l.has_cooperative)
    {
      const CooperativeLabelInfo& c = l.cooperative;
      o["from_side"] = c.from_side;
      o["veh_pointcloud_timestamp"] = timestampText(c.veh_pointcloud_timestamp_us);
      o["inf_pointcloud_timestamp"] = timestampText(c.inf_pointcloud_timestamp_us);
      o["veh_frame_id"] = absentAsMinusOne(c.veh_frame_id);
      o["inf_frame_id"] = absentAsMinusOne(c.inf_frame_id);
      o["veh_track_id"] = absentAsMinusOne(c.veh_track_id);
      o["inf_track_id"] = absentAsMinusOne(c.inf_track_id);
      o["veh_token"] = absentAsMinusOne(c.veh_token);
      o["inf_token"] = absentAsMinusOne(c.inf_token);
    }
    list.push_back(o);
  }
  detail::writeJsonFile(path, list);
}

}  // namespace data
}  // namespace dh_vlm
