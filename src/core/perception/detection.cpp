// Class indices and association groups of the DAIR-V2X classes.
#include "dh_vlm/perception/detection.h"

namespace dh_vlm
{
namespace perception
{
int classIndex(data::ObjectClass cls)
{
  const int i = static_cast<int>(cls);
  return i >= 0 && i < kNumClasses ? i : -1;
}

data::ObjectClass classAt(int index)
{
  return index >= 0 && index < kNumClasses ? static_cast<data::ObjectClass>(index) : data::ObjectClass::kUnknown;
}

ClassGroup classGroup(data::ObjectClass cls)
{
  switch (cls)
  {
    case data::ObjectClass::kCar:
    case data::ObjectClass::kVan:
      return ClassGroup::kVehicle;
    case data::ObjectClass::kTruck:
    case data::ObjectClass::kBus:
      return ClassGroup::kLargeVehicle;
    case data::ObjectClass::kPedestrian:
      return ClassGroup::kPedestrian;
    case data::ObjectClass::kCyclist:
    case data::ObjectClass::kTricyclist:
    case data::ObjectClass::kMotorcyclist:
    case data::ObjectClass::kBarrowlist:
      return ClassGroup::kRider;
    case data::ObjectClass::kTrafficCone:
      return ClassGroup::kStatic;
    default:
      return ClassGroup::kUnknown;
  }
}

}  // namespace perception
}  // namespace dh_vlm
