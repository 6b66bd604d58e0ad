// DAIR-V2X calibration files: rigid transforms and camera intrinsics.
#include "dh_vlm/data/calib.h"

#include "dh_vlm/common/error.h"
#include "json_util.h"

#include <Eigen/SVD>

namespace dh_vlm
{
namespace data
{
using detail::Json;

namespace
{
Eigen::Isometry3d parseTransform(const Json& j, const std::string& path, const std::string& parent)
{
  const Eigen::MatrixXd r =
      detail::toMatrix(detail::member(j, "rotation", path, parent), 3, 3, path, detail::joinField(parent, "rotation"));
  const Eigen::MatrixXd t = detail::toMatrix(detail::member(j, "translation", path, parent), 3, 1, path,
                                             detail::joinField(parent, "translation"));
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = r;
  out.translation() = t.col(0);
  return out;
}

Json transformToJson(const Eigen::Isometry3d& t)
{
  Json j;
  j["rotation"] = detail::matrixToJson(t.linear());
  j["translation"] = detail::matrixToJson(t.translation());
  return j;
}
}  // namespace

TransformCalib readTransformCalib(const std::string& path, bool nested)
{
  const Json j = detail::readJsonFile(path);
  TransformCalib out;
  if (nested)
    out.transform = parseTransform(detail::member(j, "transform", path, ""), path, "transform");
  else
    out.transform = parseTransform(j, path, "");
  if (detail::hasMember(j, "relative_error"))
  {
    const Json& e = j.at("relative_error");
    // Releases write "" (or {"delta_x": "", ...}) where no error was measured.
    const bool empty_string = e.is_string() && e.get<std::string>().empty();
    if (!empty_string)
    {
      const Json& dx = detail::member(e, "delta_x", path, "relative_error");
      const Json& dy = detail::member(e, "delta_y", path, "relative_error");
      const bool blank =
          (dx.is_string() && dx.get<std::string>().empty()) || (dy.is_string() && dy.get<std::string>().empty());
      if (!blank)
        out.relative_error = SystemErrorOffset{detail::toNumber(dx, path, "relative_error.delta_x"),
                                               detail::toNumber(dy, path, "relative_error.delta_y")};
    }
  }
  return out;
}

Eigen::Isometry3d readTransform(const std::string& path, bool nested)
{
  return readTransformCalib(path, nested).transform;
}

Eigen::Isometry3d readLidarToNovatel(const std::string& path)
{
  return readTransform(path, true);
}

void writeTransform(const std::string& path, const Eigen::Isometry3d& transform, bool nested)
{
  Json j = transformToJson(transform);
  if (nested)
  {
    Json outer;
    outer["transform"] = j;
    j = outer;
  }
  detail::writeJsonFile(path, j);
}

Eigen::Isometry3d orthonormalized(const Eigen::Isometry3d& transform)
{
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(transform.linear(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  // A reflection (det < 0) is turned into the nearest rotation by flipping the weakest axis.
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0.0 ? -1.0 : 1.0;
  Eigen::Isometry3d out = transform;
  out.linear() = svd.matrixU() * d * svd.matrixV().transpose();
  return out;
}

CameraIntrinsic readCameraIntrinsic(const std::string& path)
{
  const Json j = detail::readJsonFile(path);
  CameraIntrinsic out;
  if (detail::hasMember(j, "cam_K"))
    out.K = detail::toMatrix(j.at("cam_K"), 3, 3, path, "cam_K");
  else if (detail::hasMember(j, "P"))
    out.K = detail::toMatrix(j.at("P"), 3, 4, path, "P").leftCols(3);
  else
    throw Error(path, "cam_K", "missing (and no P either)");
  if (detail::hasMember(j, "cam_D"))
  {
    const Json& d = j.at("cam_D");
    if (!d.is_array())
      throw Error(path, "cam_D", "expected a list of numbers");
    for (std::size_t i = 0; i < d.size(); ++i)
      out.D.push_back(detail::toNumber(d[i], path, detail::indexField("cam_D", i)));
  }
  if (detail::hasMember(j, "width"))
    out.width = detail::toInt(j.at("width"), path, "width");
  if (detail::hasMember(j, "height"))
    out.height = detail::toInt(j.at("height"), path, "height");
  return out;
}

void writeCameraIntrinsic(const std::string& path, const CameraIntrinsic& intrinsic)
{
  Json j;
  Json k = Json::array();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      k.push_back(intrinsic.K(r, c));
  j["cam_K"] = k;
  j["cam_D"] = intrinsic.D;
  if (intrinsic.width > 0)
    j["width"] = intrinsic.width;
  if (intrinsic.height > 0)
    j["height"] = intrinsic.height;
  detail::writeJsonFile(path, j);
}

}  // namespace data
}  // namespace dh_vlm
