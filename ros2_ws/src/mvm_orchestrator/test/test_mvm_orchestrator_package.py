"""Checks of the mvm_orchestrator package: it imports, and package.xml names its dependencies."""

import importlib
from pathlib import Path
import xml.etree.ElementTree as ElementTree

PACKAGE = 'mvm_orchestrator'
ROOT = Path(__file__).resolve().parent.parent


def test_package_imports_and_is_documented():
    module = importlib.import_module(PACKAGE)
    assert module.__doc__ and PACKAGE in module.__doc__


def test_package_xml_names_the_package_and_its_dependencies():
    xml = ElementTree.parse(ROOT / 'package.xml').getroot()
    assert xml.findtext('name') == PACKAGE
    exec_depends = {element.text for element in xml.iter('exec_depend')}
    assert {'rclpy', 'photonic_interfaces', 'photonic_mesh'} <= exec_depends
