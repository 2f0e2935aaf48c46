// Boost.Serialization of pin.Model (its saveToString text archive) into the compiled plant.
// Its own translation unit: it compiles about as long as plant_step.cpp, so both build at once.

#include <exception>
#include <string>

#include "pinocchio/multibody.hpp"
#include "pinocchio/serialization.hpp"

bool arns_load_model(const std::string& text, pinocchio::Model& model, std::string& error) {
  try {
    model.loadFromString(text);
    return true;
  } catch (const std::exception& failure) {
    error = failure.what();
    return false;
  }
}
