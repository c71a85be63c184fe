// boost.python bindings of the capsule-box residual, module moirl_ros.native._native.
//
// The crocoddyl wheel ships no binding headers, but boost.python's registry is global: once
// `crocoddyl` is imported, bp::bases<crocoddyl::ResidualModelAbstract> finds its Python class
// and the std::shared_ptr converters crocoddyl registered, so CostModelResidual accepts our
// residual and calls it through the C++ vtable (no Python in the solver loop).

#include <boost/python.hpp>

#include "capsule_box.hpp"

namespace bp = boost::python;

namespace moirl_ros {
namespace {

typedef ResidualModelCapsuleBox Model;
typedef ResidualDataCapsuleBox Data;
typedef crocoddyl::ResidualDataAbstract DataBase;
typedef Eigen::VectorXd VectorXd;

void calc_xu(Model& self, const std::shared_ptr<DataBase>& data, const VectorXd& x,
             const VectorXd& u) {
  self.calc(data, x, u);
}
void calc_x(Model& self, const std::shared_ptr<DataBase>& data, const VectorXd& x) {
  self.calc(data, x);
}
void calcDiff_xu(Model& self, const std::shared_ptr<DataBase>& data, const VectorXd& x,
                 const VectorXd& u) {
  self.calcDiff(data, x, u);
}
void calcDiff_x(Model& self, const std::shared_ptr<DataBase>& data, const VectorXd& x) {
  self.calcDiff(data, x);
}

Eigen::Vector3d get_half_extents(const Model& self) { return self.get_half_extents(); }
void set_half_extents(Model& self, const Eigen::Vector3d& h) { self.set_half_extents(h); }
pinocchio::SE3 get_box(const Model& self) { return self.get_box_placement(); }
void set_box(Model& self, const pinocchio::SE3& M) { self.set_box_placement(M); }
pinocchio::SE3 get_capsule(const Model& self) { return self.get_capsule_placement(); }
std::size_t get_joint_id(const Model& self) { return self.get_joint_id(); }

Eigen::Vector3d data_point(const Data& d) { return d.point; }
Eigen::Vector3d data_normal(const Data& d) { return d.normal; }
Eigen::MatrixXd data_J(const Data& d) { return d.J; }
Eigen::MatrixXd data_Jp(const Data& d) { return d.Jp; }

bp::tuple segment_box(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                      const Eigen::Vector3d& h) {
  const SegmentBoxResult r = segmentBoxDistance(a, b, h);
  return bp::make_tuple(r.distance, r.t, Eigen::Vector3d(r.normal));
}

}  // namespace
}  // namespace moirl_ros

BOOST_PYTHON_MODULE(_native) {
  using namespace moirl_ros;
  // Registers ResidualModelAbstract, the multibody state, data collectors and (through
  // pinocchio) SE3 and the Eigen converters this module relies on.
  bp::import("pinocchio");
  bp::import("crocoddyl");

  bp::def("segment_box_distance", &segment_box, bp::args("a", "b", "half_extents"),
          "Signed distance from segment a-b to the box |p_i| <= half_extents_i (box frame).\n\n"
          "Returns (distance, t, normal): distance > 0 apart, < 0 penetration; t in [0, 1] of\n"
          "the witness point; normal (3,) = d distance / d point.");

  bp::register_ptr_to_python<std::shared_ptr<Model> >();
  bp::class_<Model, bp::bases<crocoddyl::ResidualModelAbstract> >(
      "ResidualModelCapsuleBox",
      "Signed distance (nr = 1) between a capsule on a joint and a fixed box, minus the radius.",
      bp::init<std::shared_ptr<crocoddyl::StateMultibody>, std::size_t, pinocchio::SE3, double,
               double, pinocchio::SE3, Eigen::Vector3d, std::size_t>(
          bp::args("self", "state", "joint_id", "capsule_placement", "radius", "length",
                   "box_placement", "half_extents", "nu"),
          "Capsule: segment of `length` on the z axis of `capsule_placement` (in the joint\n"
          "frame), centred on its origin, inflated by `radius`. Box: `box_placement` in the\n"
          "world, `half_extents` (3,)."))
      .def("calc", &calc_xu, bp::args("self", "data", "x", "u"))
      .def("calc", &calc_x, bp::args("self", "data", "x"))
      .def("calcDiff", &calcDiff_xu, bp::args("self", "data", "x", "u"))
      .def("calcDiff", &calcDiff_x, bp::args("self", "data", "x"))
      .def("createData", &Model::createData, bp::with_custodian_and_ward_postcall<0, 2>(),
           bp::args("self", "data"), "Create the residual data (data: DataCollectorMultibody).")
      .add_property("joint_id", &get_joint_id)
      .add_property("capsule_placement", &get_capsule)
      .add_property("radius", &Model::get_radius)
      .add_property("length", &Model::get_length)
      .add_property("box_placement", &get_box, &set_box)
      .add_property("half_extents", &get_half_extents, &set_half_extents);

  bp::register_ptr_to_python<std::shared_ptr<Data> >();
  bp::class_<Data, bp::bases<crocoddyl::ResidualDataAbstract> >(
      "ResidualDataCapsuleBox", "Data of ResidualModelCapsuleBox.",
      bp::init<Model*, crocoddyl::DataCollectorAbstract*>(
          bp::args("self", "model", "data"))[bp::with_custodian_and_ward<1, 3>()])
      .def_readonly("t", &Data::t, "segment parameter of the witness point, in [0, 1]")
      .add_property("point", &data_point, "(3,) witness point on the capsule axis, world")
      .add_property("normal", &data_normal, "(3,) d distance / d point, world")
      .add_property("J", &data_J, "(6, nv) joint Jacobian, LOCAL_WORLD_ALIGNED")
      .add_property("Jp", &data_Jp, "(3, nv) Jacobian of the witness point");
}
