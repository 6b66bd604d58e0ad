// Label files of DAIR-V2X / V2X-Seq-SPD (JSON lists of boxes): tolerant reading (numbers or
// strings for numeric fields, any class casing, optional cooperative and world_8_points fields)
// and writing in the SPD layout.
#pragma once

#include "dh_vlm/data/types.h"

#include <string>
#include <vector>

namespace dh_vlm
{
namespace data
{
// Throws dh_vlm::Error(path, "[i].field", ...) on a missing file, malformed JSON or a bad field.
std::vector<Label> readLabels(const std::string& path);

// Writes the list; cooperative fields only for labels with has_cooperative, world_8_points only
// when non-empty. Creates parent directories.
void writeLabels(const std::string& path, const std::vector<Label>& labels);

}  // namespace data
}  // namespace dh_vlm
